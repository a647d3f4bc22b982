//! The app's model, free of any widget code: the scene being edited, the
//! running simulation, the frame time budget, interaction and history.
//! Everything the window does goes through here, so tests can drive it.

use super::stepper::{Done, Stepper};
use super::validation::Overlay;
use flot::diagnostics::Diagnostics;
use flot::scene::{Block, Domain, SolverConfig};
use flot::sim::PointForce;
use flot::{Scene, SimError, Simulation, Vec2};
use std::collections::VecDeque;
use web_time::Instant;

/// Longest wall-clock frame interval the simulation tries to catch up with (s);
/// longer pauses (window dragged, debugger) are not replayed.
pub const MAX_FRAME_DT: f64 = 0.1;
/// Most history samples kept for the plots.
const HISTORY_LEN: usize = 4000;

/// What the mouse does on the canvas.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ToolKind {
    /// Pull fluid toward the cursor (left drag).
    Attract,
    /// Push fluid away (right drag).
    Repel,
    /// Add fluid (Shift + drag); smoke on grid scenes.
    Pour,
    /// Remove fluid (Ctrl + drag); smoke on grid scenes.
    Erase,
    /// Move the obstacle grabbed under the cursor (grid scenes, left drag
    /// that starts on an obstacle).
    Drag,
    /// Paint solid walls (grid scenes, Alt + drag).
    Paint,
    /// Erase painted walls (grid scenes, Alt + right drag).
    Unpaint,
}

/// The mouse tool active during this frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interaction {
    /// Which tool.
    pub kind: ToolKind,
    /// Cursor position (m).
    pub position: Vec2,
    /// Radius of influence (m).
    pub radius: f32,
    /// Peak acceleration of attract/repel (m/s²), > 0.
    pub strength: f32,
    /// Cursor velocity (m/s), given to poured fluid.
    pub velocity: Vec2,
}

/// A change made to the running simulation by a mouse tool or an edit: what
/// the stepping thread must also apply to the simulation it advances.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Replace the point forces (attract / repel).
    Forces(Vec<PointForce>),
    /// Pour fluid in a disc (m) with a velocity (m/s).
    AddFluid {
        /// Disc centre (m).
        center: Vec2,
        /// Disc radius (m).
        radius: f32,
        /// Velocity of the new fluid (m/s).
        velocity: Vec2,
    },
    /// Erase fluid in a disc.
    RemoveFluid {
        /// Disc centre (m).
        center: Vec2,
        /// Disc radius (m).
        radius: f32,
    },
    /// Move an obstacle toward a target centre.
    MoveObstacle {
        /// Obstacle index.
        index: usize,
        /// Target centre (m).
        target: Vec2,
    },
    /// Paint (or erase) solid cells in a disc (grid scenes).
    Paint {
        /// Disc centre (m).
        center: Vec2,
        /// Disc radius (m).
        radius: f32,
        /// Solid (true) or open (false).
        solid: bool,
    },
    /// Apply an edited scene that needs no rebuild.
    SetScene(Box<Scene>),
}

impl Command {
    /// Applies the change to `sim`; returns how many particles or cells it
    /// touched.
    pub fn apply(&self, sim: &mut Simulation) -> Result<usize, String> {
        let solver = sim.solver_mut();
        let touched = match self {
            Command::Forces(f) => {
                solver.set_forces(f);
                Ok(0)
            }
            Command::AddFluid {
                center,
                radius,
                velocity,
            } => solver.add_fluid(*center, *radius, *velocity),
            Command::RemoveFluid { center, radius } => solver.remove_fluid(*center, *radius),
            Command::MoveObstacle { index, target } => {
                solver.move_obstacle(*index, *target).map(|()| 0)
            }
            Command::Paint {
                center,
                radius,
                solid,
            } => Ok(solver
                .grid_mut()
                .map_or(0, |g| g.paint_solid(*center, *radius, *solid))),
            Command::SetScene(scene) => {
                return sim
                    .set_scene((**scene).clone())
                    .map(|_| 0)
                    .map_err(|e| e.to_string());
            }
        };
        touched.map_err(|e| e.to_string())
    }
}

/// Steps `sim` toward `wanted` more simulated seconds, in at most `substeps`
/// steps and `budget` seconds of stepping (the window's frame, or a job of
/// the stepping thread).
pub fn run_steps(
    sim: &mut Simulation,
    wanted: f64,
    substeps: u32,
    budget: f64,
) -> (Result<(), SimError>, FrameReport) {
    let goal = sim.time() + wanted;
    let start = Instant::now();
    let totals = sim.solver().counters().total().to_vec();
    let before = sim.time();
    let mut steps = 0u32;
    let mut result = Ok(());
    while sim.time() < goal - 1e-12 && steps < substeps {
        let limit = goal - sim.time();
        result = sim.solver_mut().step(limit);
        steps += 1;
        if result.is_err() || start.elapsed().as_secs_f64() > budget {
            break;
        }
    }
    let report = FrameReport {
        steps,
        step_seconds: start.elapsed().as_secs_f64(),
        advanced: sim.time() - before,
        wanted,
        phases: phases(sim, &totals, steps),
    };
    (result, report)
}

/// Mean seconds per step in each solver phase since the counter totals were
/// `before`, over `steps` steps (empty for none).
fn phases(sim: &Simulation, before: &[f64], steps: u32) -> Vec<(&'static str, f64)> {
    if steps == 0 {
        return Vec::new();
    }
    let counters = sim.solver().counters();
    counters
        .names()
        .iter()
        .zip(counters.total().iter().zip(before))
        .map(|(n, (after, before))| (*n, (after - before) / steps as f64))
        .collect()
}

/// One sample of the plotted quantities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Simulated time (s).
    pub time: f64,
    /// Kinetic energy (J/m).
    pub kinetic_energy: f64,
    /// Max compression error ρ/ρ₀ − 1.
    pub max_density_error: f64,
}

/// What the last frame of stepping achieved.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FrameReport {
    /// Steps taken this frame.
    pub steps: u32,
    /// Wall-clock time spent stepping (s).
    pub step_seconds: f64,
    /// Simulated time advanced (s).
    pub advanced: f64,
    /// Simulated time the frame asked for (time scale × frame interval).
    pub wanted: f64,
    /// Mean seconds per step in each solver phase (names from the counters).
    pub phases: Vec<(&'static str, f64)>,
}

/// The app's model.
pub struct AppState {
    /// The scene as edited (equal to the simulation's scene once applied).
    pub scene: Scene,
    /// The scene as loaded, for "reset to defaults".
    pub defaults: Scene,
    /// Where the scene came from: a built-in name or a file path.
    pub source: String,
    /// The simulation.
    pub sim: Simulation,
    /// Whether stepping is paused.
    pub paused: bool,
    /// Set when the simulation went unstable (stepping stops until reset).
    pub failure: Option<String>,
    /// Last refused edit or load (shown in the panel).
    pub message: Option<String>,
    /// Samples for the plots.
    pub history: Vec<Sample>,
    /// Published data the scene can be compared with, live.
    pub overlay: Option<Overlay>,
    /// The dam break's surge front (T, Z) since the start, for the overlay.
    pub front: Vec<[f64; 2]>,
    /// The last frame's stepping.
    pub report: FrameReport,
    /// Smoothed ratio of simulated to requested time (1 = keeping up).
    pub speed_ratio: f64,
    /// Steps per wall-clock second, over the last second.
    pub steps_per_second: f64,
    /// Bumped whenever the particles or the scene may have changed (the
    /// canvas re-rasterises only then).
    pub generation: u64,
    /// The obstacle being dragged and the offset from the cursor to its
    /// centre, kept while the button stays down so that it does not jump.
    pub grabbed: Option<(usize, Vec2)>,
    window_start: Option<Instant>,
    window_steps: u64,
    /// The stepping thread, when stepping runs off the window's thread
    /// ([`AppState::step_on_worker`]); `None` steps within the frame.
    stepper: Option<Stepper>,
    /// Commands applied to `sim` that no job has taken yet.
    pending: Vec<Command>,
    /// Commands that went out with each job not back yet (its number, oldest
    /// first): a result of an earlier job has not seen them.
    sent: VecDeque<(u64, Vec<Command>)>,
    /// `sim`'s diagnostics, taken once per state shown ([`AppState::diagnostics`]);
    /// `None` after a change.
    diagnostics: Option<Diagnostics>,
}

impl std::fmt::Debug for AppState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AppState")
            .field("source", &self.source)
            .field("paused", &self.paused)
            .field("sim", &self.sim)
            .finish()
    }
}

impl AppState {
    /// Starts on `scene`, loaded from `source` (a built-in name or a path).
    pub fn new(scene: Scene, source: impl Into<String>) -> Result<Self, flot::SceneError> {
        let sim = Simulation::new(scene)?;
        let scene = sim.scene().clone();
        let mut s = AppState {
            defaults: scene.clone(),
            scene,
            source: source.into(),
            sim,
            paused: false,
            failure: None,
            message: None,
            history: Vec::new(),
            overlay: None,
            front: Vec::new(),
            report: FrameReport::default(),
            speed_ratio: 1.0,
            steps_per_second: 0.0,
            generation: 0,
            grabbed: None,
            window_start: None,
            window_steps: 0,
            stepper: None,
            pending: Vec::new(),
            sent: VecDeque::new(),
            diagnostics: None,
        };
        s.overlay = Overlay::detect(&s.scene);
        s.record();
        Ok(s)
    }

    /// Loads a built-in scene or (natively) a TOML file and starts it; on
    /// error the current scene stays and the message says why.
    pub fn load(&mut self, spec: &str) -> Result<(), String> {
        let spec = spec.trim();
        #[cfg(not(target_arch = "wasm32"))]
        let scene = crate::cli::load_scene(spec, &[]).map_err(|e| format!("{e:#}"))?;
        // A page has no file system: built-in names only.
        #[cfg(target_arch = "wasm32")]
        let scene = Scene::builtin(spec).map_err(|e| e.to_string())?;
        self.start(scene, spec)
    }

    /// Starts the scene given as TOML text (pasted into the panel); on
    /// error the current scene stays and the message says why.
    pub fn load_toml(&mut self, text: &str) -> Result<(), String> {
        let scene = Scene::from_toml(text).map_err(|e| format!("in the pasted scene: {e}"))?;
        self.start(scene, "")
    }

    fn start(&mut self, scene: Scene, source: &str) -> Result<(), String> {
        let sim = Simulation::new(scene).map_err(|e| e.to_string())?;
        self.scene = sim.scene().clone();
        self.defaults = self.scene.clone();
        self.source = source.to_string();
        self.sim = sim;
        self.after_restart();
        Ok(())
    }

    /// Applies an edit of the scene: live when the solver allows it, by
    /// rebuilding otherwise. A refused edit leaves everything as it was and
    /// returns the reason (also kept in `message`).
    pub fn edit(&mut self, f: impl FnOnce(&mut Scene)) -> Result<(), String> {
        let mut next = self.scene.clone();
        f(&mut next);
        if next == self.scene {
            return Ok(());
        }
        // As `Scene::set_path` does: a value derived automatically follows the edit.
        next.refresh_automatic(&self.scene);
        self.diagnostics = None;
        match self.sim.set_scene(next) {
            Ok(restarted) => {
                self.scene = self.sim.scene().clone();
                self.message = None;
                self.generation += 1;
                self.overlay = Overlay::detect(&self.scene);
                if restarted {
                    self.after_restart();
                } else {
                    self.queue(Command::SetScene(Box::new(self.scene.clone())));
                }
                Ok(())
            }
            Err(e) => {
                let msg = e.to_string();
                self.message = Some(msg.clone());
                Err(msg)
            }
        }
    }

    /// The diagnostics of the simulation shown. They are a serial pass over
    /// the particles (14% of the window thread at 100k when the toolbar, the
    /// stats panel and the history each took them), so they are taken once per
    /// state: every change this type makes to `sim` drops them.
    pub fn diagnostics(&mut self) -> Diagnostics {
        self.diagnostics
            .get_or_insert_with(|| self.sim.diagnostics())
            .clone()
    }

    /// Number of fluid particles now.
    pub fn particle_count(&self) -> usize {
        self.sim.particles().map(|p| p.len()).unwrap_or(0)
    }

    /// Particles the scene's blocks create at start (rounded estimate; 0 for
    /// a solver without particles).
    pub fn initial_particle_count(&self) -> f64 {
        let Some(spacing) = solver_spacing(&self.scene) else {
            return 0.0;
        };
        self.scene
            .blocks
            .iter()
            .map(|b| b.estimated_count(spacing))
            .sum::<f64>()
            .round()
    }

    /// Rebuilds the scene with about `n` particles: the particle spacing (and
    /// with it h, which follows Δx) is scaled so the blocks hold `n` in all.
    pub fn set_particle_count(&mut self, n: f64) -> Result<(), String> {
        let now = self.initial_particle_count();
        if !(n.is_finite() && n >= 1.0) || now <= 0.0 {
            return Err(format!("cannot set the particle count to {n}"));
        }
        if n.round() == now {
            return Ok(());
        }
        let f = n / now;
        let shrink = (1.0 / f).sqrt() as f32;
        self.edit(|s| {
            scale_spacing(&mut s.solver, shrink);
            for b in &mut s.blocks {
                if let Some(c) = b.count.as_mut() {
                    *c = ((*c as f64 * f).round() as u32).max(1);
                }
                if let Some(sp) = b.spacing.as_mut() {
                    *sp *= shrink;
                }
            }
        })
    }

    /// Resizes the box to `width` × `height` (m); the fluid blocks are scaled
    /// with it so they still fit, and the scene restarts.
    pub fn set_box_size(&mut self, width: f32, height: f32) -> Result<(), String> {
        let old = self.scene.domain;
        self.edit(|s| {
            s.domain = Domain { width, height };
            let (fx, fy) = (width / old.width, height / old.height);
            for b in &mut s.blocks {
                scale_block(b, fx, fy);
            }
        })
    }

    /// Restarts the current scene from its initial state.
    pub fn reset(&mut self) {
        match self.sim.reset() {
            Ok(()) => self.after_restart(),
            Err(e) => self.message = Some(e.to_string()),
        }
    }

    /// Goes back to the scene as loaded and restarts it.
    pub fn reset_defaults(&mut self) {
        let defaults = self.defaults.clone();
        match Simulation::new(defaults) {
            Ok(sim) => {
                self.sim = sim;
                self.scene = self.sim.scene().clone();
                self.message = None;
                self.after_restart();
            }
            Err(e) => self.message = Some(e.to_string()),
        }
    }

    /// Writes the current scene as TOML; `flot run` on the file reproduces it.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn save(&self, path: &std::path::Path) -> Result<(), String> {
        std::fs::write(path, self.scene.to_toml())
            .map_err(|e| format!("cannot write `{}`: {e}", path.display()))
    }

    /// Takes exactly one solver step (the single-step control).
    pub fn step_once(&mut self) {
        // The step is taken here, on the latest state; the stepping thread
        // then continues from it.
        while let Some(done) = self.stepper.as_mut().and_then(Stepper::wait) {
            self.accept(done);
        }
        if self.failure.is_some() {
            return;
        }
        let before = self.sim.time();
        let start = Instant::now();
        let totals = self.sim.solver().counters().total().to_vec();
        let result = self.sim.step();
        let advanced = self.sim.time() - before;
        let report = FrameReport {
            steps: 1,
            step_seconds: start.elapsed().as_secs_f64(),
            advanced,
            wanted: advanced,
            phases: phases(&self.sim, &totals, 1),
        };
        self.finish_frame(result, report);
        if let Some(st) = &mut self.stepper {
            st.restart(&self.sim);
            self.pending.clear();
            self.sent.clear();
        }
    }

    /// Steps on a thread of its own from now on (the window does this; tests
    /// and the web page step within the frame, where one frame is one
    /// deterministic batch of steps).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn step_on_worker(&mut self) {
        self.stepper = Some(Stepper::new(&self.sim));
        self.pending.clear();
        self.sent.clear();
    }

    /// Whether a batch of steps is under way on the stepping thread.
    #[cfg(test)]
    pub fn stepping(&self) -> bool {
        self.stepper.as_ref().is_some_and(Stepper::busy)
    }

    /// Applies `cmd` to the simulation shown now and queues it for the
    /// stepping thread, if there is one.
    fn apply(&mut self, cmd: Command) -> Result<usize, String> {
        if !matches!(cmd, Command::Forces(_)) {
            self.diagnostics = None;
        }
        let result = cmd.apply(&mut self.sim);
        if result.is_ok() {
            self.queue(cmd);
        }
        result
    }

    fn queue(&mut self, cmd: Command) {
        if self.stepper.is_none() {
            return;
        }
        // Only the latest forces matter.
        if let (Command::Forces(_), Some(Command::Forces(last))) = (&cmd, self.pending.last_mut()) {
            if let Command::Forces(f) = cmd {
                *last = f;
            }
            return;
        }
        self.pending.push(cmd);
    }

    /// The obstacle (grid or FLIP scene) that covers `p`, if any.
    pub fn obstacle_at(&self, p: Vec2) -> Option<usize> {
        self.sim
            .solver()
            .obstacles()
            .iter()
            .position(|o| o.contains(p))
    }

    /// Applies the mouse tool (or clears it) for the coming steps.
    pub fn interact(&mut self, tool: Option<Interaction>) {
        if tool.is_none_or(|t| t.kind != ToolKind::Drag) {
            self.grabbed = None;
        }
        if let Some(t) = tool.filter(|t| t.kind == ToolKind::Drag && self.grabbed.is_none()) {
            self.grabbed = self.obstacle_at(t.position).map(|k| {
                let centre = Vec2::from(self.sim.solver().obstacles()[k].center);
                (k, centre - t.position)
            });
        }
        let mut forces = Vec::new();
        if let Some(t) = tool {
            let cmd = match t.kind {
                ToolKind::Attract | ToolKind::Repel => {
                    let sign = if t.kind == ToolKind::Attract {
                        1.0
                    } else {
                        -1.0
                    };
                    forces.push(PointForce {
                        center: t.position,
                        radius: t.radius,
                        strength: sign * t.strength,
                    });
                    None
                }
                ToolKind::Pour => Some(Command::AddFluid {
                    center: t.position,
                    radius: t.radius,
                    velocity: t.velocity,
                }),
                ToolKind::Erase => Some(Command::RemoveFluid {
                    center: t.position,
                    radius: t.radius,
                }),
                ToolKind::Drag => self.grabbed.map(|(index, offset)| Command::MoveObstacle {
                    index,
                    target: t.position + offset,
                }),
                ToolKind::Paint | ToolKind::Unpaint => Some(Command::Paint {
                    center: t.position,
                    radius: t.radius,
                    solid: t.kind == ToolKind::Paint,
                }),
            };
            match cmd.map_or(Ok(0), |c| self.apply(c)) {
                Ok(0) => {}
                Ok(_) => self.generation += 1,
                Err(e) => self.message = Some(e),
            }
        }
        // Cannot fail: every solver takes point forces.
        let _ = self.apply(Command::Forces(forces));
    }

    /// Advances the simulation for one displayed frame `frame_dt` seconds
    /// after the previous one: simulated time advances by time scale ×
    /// frame_dt, in at most `run.substeps` steps and `budget` seconds of stepping.
    pub fn advance_frame(&mut self, frame_dt: f64, budget: f64) {
        if self.stepper.is_some() {
            self.advance_on_worker(frame_dt);
            return;
        }
        if self.paused || self.failure.is_some() {
            self.report = FrameReport::default();
            self.count_steps(0);
            return;
        }
        let wanted = self.scene.run.time_scale as f64 * frame_dt.clamp(0.0, MAX_FRAME_DT);
        let (result, report) = run_steps(&mut self.sim, wanted, self.scene.run.substeps, budget);
        self.finish_frame(result, report);
    }

    /// [`AppState::advance_frame`] with the stepping thread: takes the
    /// batches of steps that came back, if any, and sends the next one.
    fn advance_on_worker(&mut self, frame_dt: f64) {
        while let Some(done) = self.stepper.as_mut().and_then(Stepper::poll) {
            self.accept(done);
        }
        let Some(st) = self.stepper.as_mut() else {
            return;
        };
        if st.stopped() && self.failure.is_none() {
            self.failure =
                Some("the stepping thread stopped (a solver panicked): Reset starts again".into());
            self.paused = true;
        }
        if self.paused || self.failure.is_some() {
            st.pause();
        } else if st.ready() {
            let commands = std::mem::take(&mut self.pending);
            let seq = st.dispatch(commands.clone(), self.scene.run, frame_dt);
            self.sent.push_back((seq, commands));
        }
    }

    /// Shows the state a batch of steps reached, with the commands it has
    /// not seen applied again: those of later jobs, then those not sent.
    fn accept(&mut self, done: Done) {
        while self.sent.front().is_some_and(|(seq, _)| *seq <= done.seq) {
            self.sent.pop_front();
        }
        self.sim = *done.sim;
        for c in self.sent.iter().flat_map(|(_, c)| c).chain(&self.pending) {
            // Errors were shown when the command was first applied.
            let _ = c.apply(&mut self.sim);
        }
        self.finish_frame(done.result, done.report);
    }

    /// Whether the simulation runs visibly slower than asked (time scale).
    pub fn slower_than_asked(&self) -> bool {
        !self.paused && self.failure.is_none() && self.speed_ratio < 0.95
    }

    /// Takes in the state that a batch of steps reached (`sim` has stepped,
    /// or was replaced by the worker's copy).
    fn finish_frame(&mut self, result: Result<(), SimError>, mut report: FrameReport) {
        self.diagnostics = None;
        if report.steps == 0 {
            report.phases = self.report.phases.clone();
        }
        if report.wanted > 0.0 {
            let ratio = (report.advanced / report.wanted).min(1.0);
            self.speed_ratio = 0.9 * self.speed_ratio + 0.1 * ratio;
        }
        self.count_steps(report.steps as u64);
        if report.steps > 0 {
            self.generation += 1;
        }
        self.report = report;
        if let Err(e) = result {
            self.failure = Some(e.to_string());
            self.paused = true;
        }
        self.record();
    }

    fn count_steps(&mut self, steps: u64) {
        let now = Instant::now();
        let start = *self.window_start.get_or_insert(now);
        self.window_steps += steps;
        let elapsed = now.duration_since(start).as_secs_f64();
        if elapsed >= 1.0 {
            self.steps_per_second = self.window_steps as f64 / elapsed;
            self.window_start = Some(now);
            self.window_steps = 0;
        }
    }

    fn record(&mut self) {
        let d = self.diagnostics();
        if self.history.last().is_some_and(|s| s.time >= d.time) {
            return;
        }
        if self.history.len() >= HISTORY_LEN {
            // Keep every other old sample: the plot spans the whole run.
            let kept: Vec<Sample> = self.history.iter().step_by(2).copied().collect();
            self.history = kept;
        }
        self.history.push(Sample {
            time: d.time,
            kinetic_energy: d.kinetic_energy,
            max_density_error: d.max_density_error,
        });
        if let (Some(o), Some(p)) = (&self.overlay, self.sim.particles())
            && let Some(sample) = o.front_sample(d.time, &p)
        {
            // Bounded like the history; the reference ends at T ≈ 3.3, and the
            // front meets the far wall soon after.
            if self.front.len() < HISTORY_LEN {
                self.front.push(sample);
            }
        }
    }

    fn after_restart(&mut self) {
        self.diagnostics = None;
        if let Some(st) = &mut self.stepper {
            if st.stopped() {
                *st = Stepper::new(&self.sim);
            } else {
                st.restart(&self.sim);
            }
            self.pending.clear();
            self.sent.clear();
        }
        self.generation += 1;
        self.failure = None;
        self.history.clear();
        self.front.clear();
        self.overlay = Overlay::detect(&self.scene);
        self.report = FrameReport::default();
        self.speed_ratio = 1.0;
        self.record();
    }
}

/// The solver's particle spacing (m); `None` for a solver without particles.
pub fn solver_spacing(scene: &Scene) -> Option<f32> {
    match &scene.solver {
        SolverConfig::Sph(p) => Some(p.spacing),
        SolverConfig::Flip(p) => Some(p.particle_spacing(&scene.domain)),
        SolverConfig::Grid(_) => None,
    }
}

fn scale_spacing(solver: &mut SolverConfig, factor: f32) {
    match solver {
        SolverConfig::Sph(p) => p.spacing *= factor,
        // FLIP's particle spacing is half a cell: scale the grid instead.
        SolverConfig::Flip(p) => {
            p.resolution = ((p.resolution as f32 / factor).round() as u32).max(1)
        }
        SolverConfig::Grid(_) => {}
    }
}

fn scale_block(b: &mut Block, fx: f32, fy: f32) {
    b.x *= fx;
    b.width *= fx;
    b.y *= fy;
    b.height *= fy;
}
