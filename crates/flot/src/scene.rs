//! Scenes: the serde description of a simulation (domain, gravity, fluid
//! blocks, solver and its parameters), loaded from TOML, validated against
//! the parameter schema, and editable by dotted path (`--set a.b.0.c=v`).

use crate::error::SceneError;
use crate::flip::FlipParams;
use crate::grid::GridParams;
use crate::params::{ParamSpec, allowed_for, join, validate_all};
use crate::sph::SphParams;
use glam::Vec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Most particles a scene may create (memory guard: ~100 B per particle).
pub const MAX_PARTICLES: usize = 20_000_000;

/// Most cells of an SPH neighbour grid (cells of about h/2 over the domain;
/// 4 bytes each, and the fluid and the wall particles have one each). The
/// seed's random scene at spacing 1e-5 m asked for 1.6e12 and aborted on the
/// allocation before this check.
pub const MAX_GRID_CELLS: usize = 100_000_000;

/// A complete simulation description.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Short name (built-in scenes use it as their identifier).
    pub name: String,
    /// One line saying what the scene shows.
    #[serde(default)]
    pub description: String,
    /// Gravity vector (m/s²). Default (0, −9.81).
    #[serde(default = "default_gravity")]
    pub gravity: [f32; 2],
    /// The rectangular domain [0, width] × [0, height]; its sides are walls.
    pub domain: Domain,
    /// Playback settings for the app (ignored by `flot run`).
    #[serde(default)]
    pub run: RunParams,
    /// Which solver runs the scene, with its parameters.
    pub solver: SolverConfig,
    /// Rectangles initially filled with fluid (SPH particles; for the grid
    /// solver, smoke of concentration 1 moving at the block velocity).
    #[serde(default)]
    pub blocks: Vec<Block>,
}

fn default_gravity() -> [f32; 2] {
    [0.0, -9.81]
}

/// The simulation box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Domain {
    /// Width (m), 1e-3 ..= 1e4.
    pub width: f32,
    /// Height (m), 1e-3 ..= 1e4.
    pub height: f32,
}

impl Domain {
    /// Parameter schema of the domain.
    pub fn specs() -> &'static [ParamSpec<Domain>] {
        static S: [ParamSpec<Domain>; 2] = [
            crate::param!(
                Domain,
                width,
                "box width",
                "m",
                1e-3,
                1e4,
                "Width of the domain; the left wall is at x = 0.",
                log
            ),
            crate::param!(
                Domain,
                height,
                "box height",
                "m",
                1e-3,
                1e4,
                "Height of the domain; the floor is at y = 0.",
                log
            ),
        ];
        &S
    }

    /// Upper-right corner.
    pub fn max(&self) -> Vec2 {
        Vec2::new(self.width, self.height)
    }
}

/// Playback settings used by the interactive app.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunParams {
    /// Simulated seconds per wall-clock second (1 = real time), 0.01 ..= 100.
    pub time_scale: f32,
    /// Most solver steps per displayed frame, 1 ..= 10000.
    pub substeps: u32,
}

impl Default for RunParams {
    fn default() -> Self {
        RunParams {
            time_scale: 1.0,
            substeps: 100,
        }
    }
}

impl RunParams {
    /// Parameter schema of the playback settings.
    pub fn specs() -> &'static [ParamSpec<RunParams>] {
        static S: [ParamSpec<RunParams>; 2] = [
            crate::param!(
                RunParams,
                time_scale,
                "time scale",
                "",
                0.01,
                100.0,
                "Simulated seconds per wall-clock second.",
                log
            ),
            crate::param!(
                RunParams,
                substeps,
                "max substeps",
                "",
                1.0,
                10000.0,
                "Most solver steps per displayed frame.",
                int
            ),
        ];
        &S
    }
}

/// How a block places its particles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum InitMode {
    /// Square lattice (the seed's recommended mode for a stable start).
    #[default]
    Grid,
    /// Uniform random positions from a seeded generator.
    Random,
}

/// A rectangle of fluid at t = 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Block {
    /// Left edge (m).
    pub x: f32,
    /// Bottom edge (m).
    pub y: f32,
    /// Width (m).
    pub width: f32,
    /// Height (m).
    pub height: f32,
    /// Placement of particles.
    #[serde(default)]
    pub init: InitMode,
    /// Number of particles; default: area / spacing².
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count: Option<u32>,
    /// Lattice spacing (m); default: the solver's particle spacing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spacing: Option<f32>,
    /// Random seed for `random` init and jitter.
    #[serde(default)]
    pub seed: u64,
    /// Random displacement of lattice points, as a fraction of the spacing, 0 ..= 0.5.
    #[serde(default)]
    pub jitter: f32,
    /// Initial velocity (m/s).
    #[serde(default)]
    pub velocity: [f32; 2],
}

impl Block {
    /// Particle positions and the area each particle represents (m²).
    /// Deterministic for a given seed.
    pub fn particles(&self, default_spacing: f32) -> (Vec<Vec2>, f32) {
        let area = self.width * self.height;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        match self.init {
            InitMode::Random => {
                let n = self
                    .count
                    .map(|c| c as usize)
                    .unwrap_or_else(|| {
                        (area / (default_spacing * default_spacing)).round() as usize
                    })
                    .max(1);
                let pts = (0..n)
                    .map(|_| {
                        Vec2::new(
                            self.x + rng.random::<f32>() * self.width,
                            self.y + rng.random::<f32>() * self.height,
                        )
                    })
                    .collect();
                (pts, area / n as f32)
            }
            InitMode::Grid => {
                let s = match (self.spacing, self.count) {
                    (Some(s), _) => s,
                    (None, Some(c)) => (area / c.max(1) as f32).sqrt(),
                    (None, None) => default_spacing,
                };
                let nx = ((self.width / s).round() as usize).max(1);
                let ny = ((self.height / s).round() as usize).max(1);
                let (dx, dy) = (self.width / nx as f32, self.height / ny as f32);
                let mut pts = Vec::with_capacity(nx * ny);
                for j in 0..ny {
                    for i in 0..nx {
                        let mut p = Vec2::new(
                            self.x + (i as f32 + 0.5) * dx,
                            self.y + (j as f32 + 0.5) * dy,
                        );
                        if self.jitter > 0.0 {
                            let r = Vec2::new(rng.random::<f32>() - 0.5, rng.random::<f32>() - 0.5);
                            p += r * 2.0 * self.jitter * Vec2::new(dx, dy);
                        }
                        pts.push(p);
                    }
                }
                (pts, dx * dy)
            }
        }
    }

    /// Number of particles this block will create (without building them).
    pub fn estimated_count(&self, default_spacing: f32) -> f64 {
        let area = (self.width * self.height) as f64;
        match (self.init, self.count, self.spacing) {
            (_, Some(c), None) | (InitMode::Random, Some(c), _) => c as f64,
            (InitMode::Grid, _, Some(s)) => area / (s as f64 * s as f64),
            _ => area / (default_spacing as f64 * default_spacing as f64),
        }
    }

    fn validate(&self, path: &str, domain: &Domain) -> Result<(), SceneError> {
        let num = |key: &str, v: f32, min: f64, max: f64, unit: &str| -> Result<(), SceneError> {
            let v = v as f64;
            if v.is_finite() && v >= min && v <= max {
                Ok(())
            } else {
                Err(SceneError::OutOfRange {
                    path: join(path, key),
                    value: v,
                    min,
                    max,
                    unit: unit.to_string(),
                })
            }
        };
        let (w, h) = (domain.width as f64, domain.height as f64);
        num("x", self.x, 0.0, w, " m")?;
        num("y", self.y, 0.0, h, " m")?;
        num(
            "width",
            self.width,
            1e-6,
            w - self.x as f64,
            " m (block must fit in the domain)",
        )?;
        num(
            "height",
            self.height,
            1e-6,
            h - self.y as f64,
            " m (block must fit in the domain)",
        )?;
        num("jitter", self.jitter, 0.0, 0.5, " (fraction of spacing)")?;
        if let Some(s) = self.spacing {
            num("spacing", s, 1e-5, self.width.min(self.height) as f64, " m")?;
        }
        if let Some(c) = self.count
            && (c == 0 || c as usize > MAX_PARTICLES)
        {
            return Err(SceneError::OutOfRange {
                path: join(path, "count"),
                value: c as f64,
                min: 1.0,
                max: MAX_PARTICLES as f64,
                unit: String::new(),
            });
        }
        for (k, v) in self.velocity.iter().enumerate() {
            num(&format!("velocity.{k}"), *v, -1e4, 1e4, " m/s")?;
        }
        Ok(())
    }
}

/// The solver of a scene, tagged in TOML by `solver.kind`.
#[derive(Debug, Clone, PartialEq)]
pub enum SolverConfig {
    /// Smoothed particle hydrodynamics (`kind = "sph"`).
    Sph(SphParams),
    /// Eulerian MAC grid (`kind = "grid"`).
    Grid(GridParams),
    /// PIC/FLIP particles on a MAC grid (`kind = "flip"`).
    Flip(FlipParams),
}

impl SolverConfig {
    /// The `kind` tag.
    pub fn kind(&self) -> &'static str {
        match self {
            SolverConfig::Sph(_) => "sph",
            SolverConfig::Grid(_) => "grid",
            SolverConfig::Flip(_) => "flip",
        }
    }

    /// All kinds accepted in `solver.kind`.
    pub const KINDS: &'static [&'static str] = &["sph", "grid", "flip"];

    fn from_table(mut table: toml::Table) -> Result<Self, String> {
        let kind = match table.remove("kind") {
            Some(toml::Value::String(k)) => k,
            Some(other) => {
                return Err(format!(
                    "solver.kind: expected a string, found {}; allowed: {}",
                    other.type_str(),
                    Self::KINDS.join(", ")
                ));
            }
            None => "sph".to_string(),
        };
        match kind.as_str() {
            "sph" => parse_params(table, SphParams::specs()).map(SolverConfig::Sph),
            "grid" => parse_params(table, GridParams::specs()).map(SolverConfig::Grid),
            "flip" => parse_params(table, FlipParams::specs()).map(SolverConfig::Flip),
            other => Err(format!(
                "solver.kind: unknown solver `{other}`; allowed: {}",
                Self::KINDS.join(", ")
            )),
        }
    }
}

/// The solver's parameters from its table (without `kind`). A value of the
/// wrong type is reported with its field and allowed values: parsed from a
/// table, serde's message names neither ("invalid value: integer `-1`,
/// expected u32"), so each key is then parsed alone, and the first that
/// fails is named.
fn parse_params<P: serde::de::DeserializeOwned>(
    table: toml::Table,
    specs: &[ParamSpec<P>],
) -> Result<P, String> {
    toml::Value::Table(table.clone())
        .try_into::<P>()
        .map_err(|e| {
            table
                .into_iter()
                .find_map(|(key, value)| {
                    let err = toml::Value::Table(toml::Table::from_iter([(key.clone(), value)]))
                        .try_into::<P>()
                        .err()?;
                    Some(match allowed_for(specs, &key) {
                        Some(a) => format!("solver.{key}: {}; {a}", err.message()),
                        None => format!("solver.{key}: {}", err.message()),
                    })
                })
                .unwrap_or_else(|| format!("solver: {}", e.message()))
        })
}

/// `kind` followed by the solver's own fields, written directly so that f32
/// values print as typed (`0.02`, not the widened `0.019999999552965164`).
#[derive(Serialize)]
struct Tagged<'a, T: Serialize> {
    kind: &'a str,
    #[serde(flatten)]
    params: &'a T,
}

impl Serialize for SolverConfig {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let kind = self.kind();
        match self {
            SolverConfig::Sph(params) => Tagged { kind, params }.serialize(s),
            SolverConfig::Grid(params) => Tagged { kind, params }.serialize(s),
            SolverConfig::Flip(params) => Tagged { kind, params }.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for SolverConfig {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let table = toml::Table::deserialize(d)?;
        SolverConfig::from_table(table).map_err(serde::de::Error::custom)
    }
}

/// A built-in scene: name, one-line description, TOML text.
struct Builtin {
    name: &'static str,
    toml: &'static str,
}

/// The built-in scenes, each read from `scenes/NAME.toml` at compile time.
macro_rules! builtins {
    ($($name:literal),* $(,)?) => {
        &[$(Builtin {
            name: $name,
            toml: include_str!(concat!("../../../scenes/", $name, ".toml")),
        }),*]
    };
}

const BUILTINS: &[Builtin] = builtins!(
    "dam-break",
    "hydrostatic",
    "random",
    "drop",
    "lid-cavity",
    "wind-tunnel",
    "paint",
    "dam-break-flip",
    "flip-tank",
    "taylor-green",
    "poiseuille",
);

/// Name of the scene the app opens by default.
pub const DEFAULT_SCENE: &str = "dam-break";

impl Scene {
    /// Names and descriptions of the built-in scenes.
    pub fn builtins() -> Vec<(&'static str, String)> {
        BUILTINS
            .iter()
            .map(|b| {
                let desc = Scene::from_toml(b.toml)
                    .map(|s| s.description)
                    .unwrap_or_else(|e| format!("(broken built-in: {e})"));
                (b.name, desc)
            })
            .collect()
    }

    /// A built-in scene by name, validated and resolved.
    pub fn builtin(name: &str) -> Result<Scene, SceneError> {
        let b =
            BUILTINS
                .iter()
                .find(|b| b.name == name)
                .ok_or_else(|| SceneError::UnknownScene {
                    name: name.to_string(),
                    available: BUILTINS
                        .iter()
                        .map(|b| b.name)
                        .collect::<Vec<_>>()
                        .join(", "),
                })?;
        Scene::from_toml(b.toml)
    }

    /// Parses, validates and resolves a scene from TOML text.
    pub fn from_toml(text: &str) -> Result<Scene, SceneError> {
        let scene: Scene = toml::from_str(text).map_err(|e| SceneError::Parse(e.to_string()))?;
        scene.checked()
    }

    /// The scene as TOML, every default filled.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a validated scene always serialises")
    }

    /// Validates and fills automatic values (for example the sound speed).
    pub fn checked(mut self) -> Result<Scene, SceneError> {
        self.validate()?;
        self.resolve();
        self.validate()?;
        Ok(self)
    }

    /// Checks every field against its allowed range, naming the dotted path.
    pub fn validate(&self) -> Result<(), SceneError> {
        if self.name.trim().is_empty() {
            return Err(SceneError::invalid("name", "must not be empty"));
        }
        validate_all(Domain::specs(), "domain", &self.domain)?;
        validate_all(RunParams::specs(), "run", &self.run)?;
        for (k, g) in self.gravity.iter().enumerate() {
            let v = *g as f64;
            if !(v.is_finite() && (-1000.0..=1000.0).contains(&v)) {
                return Err(SceneError::OutOfRange {
                    path: format!("gravity.{k}"),
                    value: v,
                    min: -1000.0,
                    max: 1000.0,
                    unit: " m/s²".into(),
                });
            }
        }
        match &self.solver {
            SolverConfig::Sph(p) => {
                p.validate("solver")?;
                if self.blocks.is_empty() {
                    return Err(SceneError::invalid(
                        "blocks",
                        "an SPH scene needs at least one fluid block",
                    ));
                }
                let (w, h) = (f64::from(self.domain.width), f64::from(self.domain.height));
                let cell = f64::from(p.search_radius()) / 2.0;
                let cells = (w / cell).ceil() * (h / cell).ceil();
                if cells > MAX_GRID_CELLS as f64 {
                    return Err(SceneError::invalid(
                        "solver.spacing",
                        format!(
                            "the neighbour grid over the {w} m × {h} m domain would have {cells:.3e} cells (of h/2 = {cell:.3e} m); at most {MAX_GRID_CELLS} are allowed (raise the spacing or shrink the domain)"
                        ),
                    ));
                }
                if p.walls == crate::sph::WallMode::Particles {
                    // Layers one support radius deep along the four walls, as
                    // `Boundary::new` lays them (corners aside).
                    let dx = f64::from(p.spacing);
                    let layers = (f64::from(p.support_radius()) / dx).ceil();
                    let walls = 2.0 * (w + h) / dx * layers;
                    if walls > MAX_PARTICLES as f64 {
                        return Err(SceneError::invalid(
                            "solver.spacing",
                            format!(
                                "the walls of the {w} m × {h} m domain would take {walls:.3e} wall particles; at most {MAX_PARTICLES} are allowed (raise the spacing, shrink the domain or set solver.walls = \"clamp\")"
                            ),
                        ));
                    }
                }
                let min_side = self.domain.width.min(self.domain.height);
                if p.support_radius() > 0.5 * min_side {
                    return Err(SceneError::invalid(
                        "solver.spacing",
                        format!(
                            "support radius spacing × smoothing_ratio = {} m must be at most half the smallest domain side ({} m)",
                            p.support_radius(),
                            0.5 * min_side
                        ),
                    ));
                }
            }
            SolverConfig::Grid(p) => p.validate("solver", &self.domain)?,
            SolverConfig::Flip(p) => {
                p.validate("solver", &self.domain)?;
                if self.blocks.is_empty() {
                    return Err(SceneError::invalid(
                        "blocks",
                        "a FLIP scene needs at least one fluid block",
                    ));
                }
            }
        }
        let spacing = self.default_spacing();
        let mut total = 0.0;
        for (i, b) in self.blocks.iter().enumerate() {
            b.validate(&format!("blocks.{i}"), &self.domain)?;
            total += b.estimated_count(spacing);
        }
        if total > MAX_PARTICLES as f64 {
            return Err(SceneError::invalid(
                "blocks",
                format!(
                    "the blocks would create {total:.0} particles; at most {MAX_PARTICLES} are allowed (raise the spacing)"
                ),
            ));
        }
        Ok(())
    }

    /// Particle spacing used by blocks that give neither spacing nor count.
    pub fn default_spacing(&self) -> f32 {
        match &self.solver {
            SolverConfig::Sph(p) => p.spacing,
            SolverConfig::Grid(p) => p.cell_size(&self.domain),
            SolverConfig::Flip(p) => p.particle_spacing(&self.domain),
        }
    }

    /// Height of the highest fluid block top above the floor (m).
    pub fn fluid_height(&self) -> f32 {
        self.blocks
            .iter()
            .map(|b| b.y + b.height)
            .fold(0.0, f32::max)
    }

    /// After an edit of `before` into `self`: a value that `before` had
    /// derived automatically, and that the edit left as it was, is derived
    /// again from the edited scene. So far the SPH sound speed, 10·√(2gH):
    /// `--set blocks.0.height=2.8` on the dam break raises it from 62.6 to
    /// 74.1 m/s, as a scene file with that column gets, instead of keeping
    /// the 2 m column's (a Mach number 18% higher, a density error 40%
    /// larger). A sound speed set by the user, or k, is kept. And the SPH
    /// Courant number, the method's default: `--set solver.method=dfsph` on
    /// the dam break gives DFSPH's 0.4, not WCSPH's 0.3.
    pub fn refresh_automatic(&mut self, before: &Scene) {
        let (SolverConfig::Sph(old), SolverConfig::Sph(new)) = (&before.solver, &mut self.solver)
        else {
            return;
        };
        if old.pressure_coefficient.is_none()
            && new.pressure_coefficient.is_none()
            && old.sound_speed == Some(before.automatic_sound_speed())
            && new.sound_speed == old.sound_speed
        {
            new.sound_speed = None;
        }
        if old.cfl == Some(old.method.default_cfl()) && new.cfl == old.cfl {
            new.cfl = None;
        }
    }

    /// The SPH sound speed this scene's gravity and column give by default.
    fn automatic_sound_speed(&self) -> f32 {
        SphParams::automatic_sound_speed(Vec2::from(self.gravity).length(), self.fluid_height())
    }

    fn resolve(&mut self) {
        let automatic = self.automatic_sound_speed();
        match &mut self.solver {
            SolverConfig::Sph(p) => p.resolve(automatic),
            SolverConfig::Grid(p) => p.resolve(&self.domain),
            SolverConfig::Flip(_) => {}
        }
    }

    /// The same scene run by another solver family (`sph`, `grid` or `flip`):
    /// domain, gravity, playback and blocks are kept, the solver gets its default
    /// parameters at a matching resolution (FLIP and grid cells of twice the SPH
    /// spacing, so that FLIP has four particles per cell; grid and FLIP share the
    /// resolution and the obstacles). The same kind returns the scene unchanged.
    pub fn with_solver(&self, kind: &str) -> Result<Scene, SceneError> {
        if kind == self.solver.kind() {
            return Ok(self.clone());
        }
        let w = self.domain.width;
        let (cell, obstacles) = match &self.solver {
            SolverConfig::Sph(p) => (2.0 * p.spacing, Vec::new()),
            SolverConfig::Grid(p) => (p.cell_size(&self.domain), p.obstacles.clone()),
            SolverConfig::Flip(p) => (p.cell_size(&self.domain), p.obstacles.clone()),
        };
        let resolution = (w / cell).round().clamp(4.0, 4096.0) as u32;
        let solver = match kind {
            "sph" => SolverConfig::Sph(SphParams {
                spacing: 0.5 * cell,
                ..SphParams::default()
            }),
            "grid" => SolverConfig::Grid(GridParams {
                resolution,
                obstacles,
                ..GridParams::default()
            }),
            "flip" => SolverConfig::Flip(FlipParams {
                resolution,
                obstacles,
                ..FlipParams::default()
            }),
            other => {
                return Err(SceneError::invalid(
                    "solver.kind",
                    format!(
                        "unknown solver `{other}`; allowed: {}",
                        SolverConfig::KINDS.join(", ")
                    ),
                ));
            }
        };
        Scene {
            solver,
            ..self.clone()
        }
        .checked()
    }

    /// Sets a field by dotted TOML path (array elements by index), with the
    /// same parsing and validation as a scene file. `value` is TOML
    /// (`0.02`, `"grid"`, `[0, -9.81]`); a bare word is taken as a string.
    /// `solver.kind` switches the solver family with [`Scene::with_solver`].
    pub fn set_path(&mut self, path: &str, value: &str) -> Result<(), SceneError> {
        if path == "solver.kind" {
            let kind = match parse_value(value) {
                toml::Value::String(k) => k,
                other => {
                    return Err(SceneError::invalid(
                        path,
                        format!("expected a solver name, found {}", other.type_str()),
                    ));
                }
            };
            *self = self.with_solver(&kind)?;
            return Ok(());
        }
        let mut root =
            toml::Value::try_from(&*self).map_err(|e| SceneError::invalid(path, e.to_string()))?;
        let new_value = parse_value(value);
        {
            let mut cur = &mut root;
            let keys: Vec<&str> = path.split('.').collect();
            if keys.iter().any(|k| k.is_empty()) {
                return Err(SceneError::invalid(path, "empty key in path"));
            }
            for (depth, key) in keys.iter().enumerate() {
                let here = keys[..=depth].join(".");
                let last = depth + 1 == keys.len();
                cur = match cur {
                    toml::Value::Table(t) => {
                        if last {
                            let slot = t
                                .entry(key.to_string())
                                .or_insert(toml::Value::Boolean(false));
                            *slot = coerce(slot, new_value);
                            break;
                        }
                        t.get_mut(*key)
                            .ok_or_else(|| SceneError::invalid(&here, "no such field"))?
                    }
                    toml::Value::Array(a) => {
                        let n = a.len();
                        let i: usize = key.parse().map_err(|_| {
                            let parent = keys[..depth].join(".");
                            let how = match n {
                                0 => format!("{parent} is an empty array: give the whole array"),
                                _ => format!(
                                    "{parent} is an array of {n} elements: give an index \
                                     (0 ..= {}, as in {parent}.0) or the whole array",
                                    n - 1
                                ),
                            };
                            SceneError::invalid(&here, how)
                        })?;
                        let slot = a.get_mut(i).ok_or_else(|| {
                            SceneError::invalid(
                                &here,
                                format!("index out of range, the array has {n} elements"),
                            )
                        })?;
                        if last {
                            *slot = coerce(slot, new_value);
                            break;
                        }
                        slot
                    }
                    _ => return Err(SceneError::invalid(&here, "is not a table or array")),
                };
            }
        }
        let mut scene: Scene = root.try_into().map_err(|e: toml::de::Error| {
            // The solver's errors name their field and range already.
            let message = e.message();
            let message = message
                .strip_prefix(&format!("{path}: "))
                .unwrap_or(message);
            let allowed = match path.split_once('.') {
                Some(("domain", key)) => allowed_for(Domain::specs(), key),
                Some(("run", key)) => allowed_for(RunParams::specs(), key),
                _ => None,
            };
            match allowed {
                Some(a) => SceneError::invalid(path, format!("{message}; {a}")),
                None => SceneError::invalid(path, message),
            }
        })?;
        scene.refresh_automatic(self);
        *self = scene.checked()?;
        Ok(())
    }
}

fn parse_value(text: &str) -> toml::Value {
    toml::from_str::<toml::Table>(&format!("v = {text}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(text.to_string()))
}

/// Keeps floats floats when an integer literal is given (`--set gravity.1=-5`).
fn coerce(old: &toml::Value, new: toml::Value) -> toml::Value {
    match (old, new) {
        (toml::Value::Float(_), toml::Value::Integer(i)) => toml::Value::Float(i as f64),
        (_, n) => n,
    }
}

/// The scene at `s` times its size under Froude similarity (for the tests of
/// unit consistency): lengths × s, times and velocities × √s, kinematic
/// viscosity × s^1.5, rates × 1/√s, the Tait k (a pressure) × s; an
/// automatic sound speed derived again from the scaled column. Gravity,
/// densities and the dimensionless numbers stay.
#[cfg(test)]
pub(crate) fn froude_scaled(scene: &Scene, s: f32) -> Scene {
    let (len, time) = (|x: &mut f32| *x *= s, |x: &mut f32| *x *= s.sqrt());
    let speed = |v: &mut [f32; 2]| v.iter_mut().for_each(|x| *x *= s.sqrt());
    let mut out = scene.clone();
    len(&mut out.domain.width);
    len(&mut out.domain.height);
    for b in &mut out.blocks {
        [&mut b.x, &mut b.y, &mut b.width, &mut b.height]
            .into_iter()
            .for_each(len);
        b.spacing.iter_mut().for_each(len);
        speed(&mut b.velocity);
    }
    match &mut out.solver {
        SolverConfig::Sph(p) => {
            len(&mut p.spacing);
            time(&mut p.max_dt);
            time(&mut p.gravity_ramp);
            p.fixed_dt.iter_mut().for_each(time);
            p.viscosity *= s.powf(1.5);
            // k is a pressure, ρgL.
            p.pressure_coefficient.iter_mut().for_each(len);
        }
        SolverConfig::Flip(p) => {
            time(&mut p.max_dt);
            p.fixed_dt.iter_mut().for_each(time);
            p.drift_compensation /= s.sqrt();
            assert!(p.obstacles.is_empty(), "obstacles are not scaled");
        }
        SolverConfig::Grid(_) => {
            panic!("Froude scaling is for free-surface flows; grid scenes are set by Re")
        }
    }
    // The sound speed, 10·√(2gH), derived again for the scaled column.
    out.refresh_automatic(scene);
    out.checked().expect("a scaled valid scene is valid")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An automatic sound speed follows `set_path` edits of the column and of
    /// gravity; one the user set does not.
    #[test]
    fn automatic_sound_speed_follows_the_column_and_gravity() {
        let c = |s: &Scene| match &s.solver {
            SolverConfig::Sph(p) => p.sound_speed.expect("resolved"),
            _ => unreachable!("an SPH scene"),
        };
        let auto = |g: f32, h: f32| SphParams::automatic_sound_speed(g, h);
        let mut s = Scene::builtin("dam-break").expect("built-in");
        assert_eq!(c(&s), auto(9.81, 2.0));
        s.set_path("blocks.0.height", "2.8").expect("valid");
        assert_eq!(c(&s), auto(9.81, 2.8));
        assert!((c(&s) - 74.12).abs() < 0.01, "{}", c(&s));
        s.set_path("gravity", "[0.0, -20.0]").expect("valid");
        assert_eq!(c(&s), auto(20.0, 2.8));
        // Set by the user: kept through the same edits.
        s.set_path("solver.sound_speed", "50").expect("valid");
        s.set_path("blocks.0.height", "1.5").expect("valid");
        s.set_path("gravity", "[0.0, -9.81]").expect("valid");
        assert_eq!(c(&s), 50.0);
    }

    /// The default Courant number follows the method; one the user set does not.
    #[test]
    fn default_courant_number_follows_the_method() {
        let cfl = |s: &Scene| match &s.solver {
            SolverConfig::Sph(p) => p.cfl.expect("resolved"),
            _ => unreachable!("an SPH scene"),
        };
        let mut s = Scene::builtin("dam-break").expect("built-in");
        assert_eq!(cfl(&s), 0.3);
        s.set_path("solver.method", "\"dfsph\"").expect("valid");
        assert_eq!(cfl(&s), 0.4);
        s.set_path("solver.method", "\"wcsph\"").expect("valid");
        assert_eq!(cfl(&s), 0.3);
        s.set_path("solver.cfl", "0.25").expect("valid");
        s.set_path("solver.method", "\"dfsph\"").expect("valid");
        assert_eq!(cfl(&s), 0.25);
        let err = s.set_path("solver.cfl", "0").expect_err("out of range");
        assert!(err.to_string().contains("solver.cfl"), "{err}");
    }

    #[test]
    fn builtins_parse_and_round_trip() {
        for (name, desc) in Scene::builtins() {
            let s = Scene::builtin(name).expect("built-in scene is valid");
            assert!(!desc.is_empty(), "{name} has a description");
            let again = Scene::from_toml(&s.to_toml()).expect("round trip parses");
            assert_eq!(s, again, "{name} round-trips through TOML");
        }
    }

    #[test]
    fn sph_grids_and_walls_too_large_to_allocate_are_refused() {
        // The seed's random scene places its 1000 particles whatever the
        // spacing: at 1e-5 m its neighbour grid would have 1.6e12 cells, and
        // the run aborted on the allocation.
        let mut s = Scene::builtin("random").expect("built-in");
        let err = s
            .set_path("solver.spacing", "1e-5")
            .expect_err("grid too large");
        let msg = err.to_string();
        assert!(
            msg.contains("solver.spacing") && msg.contains("neighbour grid"),
            "{msg}"
        );
        s.set_path("solver.spacing", "0.05")
            .expect("a grid of 6.4e4 cells");
        // A long thin channel: few cells, but 6e7 wall particles.
        let thin = "name = \"t\"\ndescription = \"t\"\n[domain]\nwidth = 10000.0\nheight = 0.01\n\
                    [solver]\nkind = \"sph\"\nspacing = 0.001\n\
                    [[blocks]]\nx = 0.0\ny = 0.0\nwidth = 0.1\nheight = 0.005\n";
        let msg = Scene::from_toml(thin)
            .expect_err("walls too large")
            .to_string();
        assert!(
            msg.contains("solver.spacing") && msg.contains("wall particles"),
            "{msg}"
        );
        let clamp = thin.replace("spacing = 0.001", "spacing = 0.001\nwalls = \"clamp\"");
        Scene::from_toml(&clamp).expect("clamp walls have no wall particles");
    }

    #[test]
    fn wrong_types_in_the_solver_table_name_the_field_and_its_range() {
        let file = |solver: &str| {
            format!(
                "name = \"t\"\ndescription = \"t\"\n[domain]\nwidth = 1.0\nheight = 1.0\n\
                 [solver]\n{solver}\n[[blocks]]\nx = 0.0\ny = 0.0\nwidth = 0.5\nheight = 0.5\n"
            )
        };
        for (solver, path, range) in [
            (
                "kind = \"sph\"\ndensity_reinit = -1",
                "solver.density_reinit",
                "0 ..= 100000 steps, an integer",
            ),
            (
                "kind = \"sph\"\nmax_iterations = 2.5",
                "solver.max_iterations",
                "1 ..= 10000, an integer",
            ),
            (
                "kind = \"sph\"\nviscosity = \"thick\"",
                "solver.viscosity",
                "allowed 0 ..= 100",
            ),
            (
                "kind = \"grid\"\nviscosity = true",
                "solver.viscosity",
                "allowed",
            ),
            (
                "kind = \"sph\"\nvisocsity = 0.1",
                "solver.visocsity",
                "unknown field",
            ),
            (
                "kind = \"foam\"\nviscosity = 0.1",
                "solver.kind",
                "unknown solver `foam`",
            ),
        ] {
            let err = Scene::from_toml(&file(solver))
                .expect_err("invalid")
                .to_string();
            assert!(err.contains(path) && err.contains(range), "{solver}: {err}");
        }
        let mut s = Scene::builtin("dam-break").expect("built-in");
        let err = s
            .set_path("solver.max_iterations", "-1")
            .expect_err("negative")
            .to_string();
        assert!(
            err.starts_with("solver.max_iterations: invalid value")
                && err.contains("allowed 1 ..= 10000, an integer"),
            "{err}"
        );
        let err = s
            .set_path("domain.width", "\"wide\"")
            .expect_err("a string")
            .to_string();
        assert!(
            err.starts_with("domain.width: invalid type") && err.contains("allowed"),
            "{err}"
        );
    }

    #[test]
    fn set_path_edits_nested_fields() {
        let mut s = Scene::builtin("dam-break").expect("built-in");
        s.set_path("solver.viscosity", "0.02").expect("valid");
        s.set_path("blocks.0.height", "0.5").expect("valid");
        s.set_path("gravity.1", "-5")
            .expect("integer accepted for a float");
        s.set_path("solver.kernel", "spiky")
            .expect("bare word is a string");
        let SolverConfig::Sph(p) = &s.solver else {
            panic!("dam-break is an SPH scene")
        };
        assert_eq!(p.viscosity, 0.02);
        assert_eq!(s.blocks[0].height, 0.5);
        assert_eq!(s.gravity[1], -5.0);
        assert_eq!(p.kernel, crate::kernels::KernelKind::Spiky);
    }

    #[test]
    fn a_named_key_into_an_array_says_how_to_index_it() {
        let mut s = Scene::builtin("dam-break").expect("built-in");
        let e = s
            .set_path("gravity.y", "-5")
            .expect_err("gravity is an array");
        let text = e.to_string();
        assert_eq!(error_path(&e), "gravity.y");
        assert!(
            text.contains("gravity is an array of 2 elements") && text.contains("gravity.0"),
            "{text}"
        );
        assert_eq!(s.gravity[1], -9.81, "a refused edit changes nothing");
        let mut cavity = Scene::builtin("lid-cavity").expect("built-in");
        let e = cavity
            .set_path("blocks.x", "1")
            .expect_err("the cavity has no blocks");
        assert!(e.to_string().contains("blocks is an empty array"), "{e}");
    }

    fn error_path(e: &SceneError) -> String {
        match e {
            SceneError::OutOfRange { path, .. } | SceneError::Invalid { path, .. } => path.clone(),
            SceneError::Parse(m) => m.clone(),
            SceneError::UnknownScene { name, .. } => name.clone(),
        }
    }

    #[test]
    fn invalid_values_name_their_field() {
        let cases: &[(&str, &str, &str)] = &[
            ("solver.viscosity", "-1", "solver.viscosity"),
            ("solver.viscosity", "nan", "solver.viscosity"),
            ("solver.spacing", "0", "solver.spacing"),
            ("solver.spacing", "inf", "solver.spacing"),
            ("solver.rest_density", "-1000", "solver.rest_density"),
            ("solver.gamma", "0", "solver.gamma"),
            ("solver.cfl", "5", "solver.cfl"),
            ("solver.smoothing_ratio", "100", "solver.smoothing_ratio"),
            (
                "solver.collision_damping",
                "1.5",
                "solver.collision_damping",
            ),
            ("solver.sound_speed", "-3", "solver.sound_speed"),
            ("solver.kernel", "gaussian", "solver"),
            ("solver.kind", "magic", "solver.kind"),
            ("solver.viscosty", "0.1", "viscosty"),
            ("domain.width", "0", "domain.width"),
            ("domain.height", "1e9", "domain.height"),
            ("gravity.0", "1e30", "gravity.0"),
            ("blocks.0.width", "100", "blocks.0.width"),
            ("blocks.0.x", "-1", "blocks.0.x"),
            ("blocks.0.jitter", "0.9", "blocks.0.jitter"),
            ("blocks.0.count", "0", "blocks.0.count"),
            ("blocks.7.x", "0", "blocks.7"),
            ("run.time_scale", "0", "run.time_scale"),
            ("domain.width", "\"wide\"", "domain.width"),
        ];
        for (path, value, expect) in cases {
            let mut s = Scene::builtin("dam-break").expect("built-in");
            let e = s
                .set_path(path, value)
                .expect_err(&format!("{path}={value} must fail"));
            let msg = e.to_string();
            assert!(
                error_path(&e).contains(expect) || msg.contains(expect),
                "{path}={value}: error `{msg}` does not name `{expect}`"
            );
        }
    }

    #[test]
    fn too_many_particles_is_refused() {
        let mut s = Scene::builtin("dam-break").expect("built-in");
        let e = s.set_path("solver.spacing", "0.00001").expect_err("huge");
        assert!(
            e.to_string().contains("solver.spacing") || e.to_string().contains("blocks"),
            "{e}"
        );
    }

    #[test]
    fn bad_files_are_errors_not_panics() {
        for text in [
            "",
            "name = 3",
            "[[[",
            "name = \"x\"\n[domain]\nwidth = 1\nheight = 1\n[solver]\nkind = \"sph\"\n",
        ] {
            assert!(Scene::from_toml(text).is_err(), "`{text}` must be rejected");
        }
    }

    #[test]
    fn solver_kind_switches_and_back() {
        let sph = Scene::builtin("dam-break").expect("built-in");
        let mut s = sph.clone();
        s.set_path("solver.kind", "flip").expect("switches");
        let SolverConfig::Flip(p) = &s.solver else {
            panic!("now a FLIP scene")
        };
        // SPH spacing 0.02 m: FLIP cells of 0.04 m, 125 across 5 m.
        assert_eq!(p.resolution, 125);
        assert_eq!((&s.blocks, s.domain), (&sph.blocks, sph.domain));
        s.set_path("solver.kind", "sph").expect("switches back");
        let SolverConfig::Sph(p) = &s.solver else {
            panic!("an SPH scene again")
        };
        assert!((p.spacing - 0.02).abs() < 1e-6, "spacing {}", p.spacing);
        let tank = Scene::builtin("flip-tank").expect("built-in");
        let grid = tank.with_solver("grid").expect("switches");
        let SolverConfig::Grid(g) = &grid.solver else {
            panic!("a grid scene")
        };
        assert_eq!(g.obstacles.len(), 1, "obstacles carried over");
        assert!(tank.with_solver("magic").is_err());
        assert_eq!(tank.with_solver("flip").expect("same"), tank);
    }

    #[test]
    fn random_blocks_are_seeded() {
        let s = Scene::builtin("random").expect("built-in");
        let (a, _) = s.blocks[0].particles(0.1);
        let (b, _) = s.blocks[0].particles(0.1);
        assert_eq!(a, b);
        let mut other = s.blocks[0].clone();
        other.seed += 1;
        assert_ne!(a, other.particles(0.1).0);
    }
}
