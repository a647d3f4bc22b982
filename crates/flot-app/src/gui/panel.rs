//! The toolbar and the side panel: scene picker, playback, display, mouse
//! tool, every parameter of the scene generated from the core's schema, stats.

use super::app::{DEFAULT_FRAME_CAP, FRAME_CAP, FlotApp};
use super::canvas::percent;
use crate::render::grid::GridField;
use crate::render::{ColorField, ColorRange};
use eframe::egui::{self, Color32};
use flot::Scene;
use flot::flip::FlipParams;
use flot::grid::GridParams;
use flot::kernels::KernelKind;
use flot::params::{ParamSpec, format_number};
use flot::scene::{Domain, RunParams, SolverConfig};
use flot::sph::{DensityMethod, NegativePressure, SphMethod, SphParams, WallMode, WallVelocity};

/// Parameters whose change rebuilds the simulation: their sliders apply on
/// release instead of every frame of a drag.
const REBUILDS: &[&str] = &[
    "particles",
    "domain.width",
    "domain.height",
    "solver.spacing",
    "solver.smoothing_ratio",
    "solver.rest_density",
    "solver.resolution",
];

/// What the picker's text field accepts.
#[cfg(not(target_arch = "wasm32"))]
const OPEN_HINT: &str = "scene name or file.toml";
/// A page has no files: scene files are pasted instead.
#[cfg(target_arch = "wasm32")]
const OPEN_HINT: &str = "built-in scene name";

/// A change asked for by a parameter row.
enum Change {
    Set(usize, f64),
    Unset(usize),
}

impl FlotApp {
    pub(super) fn toolbar(&mut self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            let label = if self.state.paused { "Play" } else { "Pause" };
            if ui
                .add_enabled(self.state.failure.is_none(), egui::Button::new(label))
                .on_hover_text("Space")
                .clicked()
            {
                self.toggle_pause();
            }
            if ui
                .button("Step")
                .on_hover_text("Right arrow or S")
                .clicked()
            {
                self.state.paused = true;
                self.state.step_once();
            }
            if ui.button("Reset").on_hover_text("R").clicked() {
                self.state.reset();
            }
            ui.separator();
            ui.toggle_value(&mut self.settings.show_panel, "Panel");
            ui.toggle_value(&mut self.settings.show_plots, "Plots");
            ui.separator();
            let d = self.state.diagnostics();
            let size = match self.state.sim.grid() {
                Some(g) => format!("{} × {} cells", g.nx, g.ny),
                None => format!("{} particles", d.particles),
            };
            ui.label(format!(
                "{:.0} FPS · {:.0} steps/s · t = {:.3} s · dt = {} s · {size}",
                1.0 / self.frame_seconds.max(1e-6),
                self.state.steps_per_second,
                d.time,
                format_number(d.dt, 3),
            ));
            if self.state.paused && self.state.failure.is_none() {
                ui.colored_label(Color32::from_rgb(255, 210, 120), "paused");
            }
        });
    }

    pub(super) fn panel(&mut self, ui: &mut egui::Ui) {
        self.scene_section(ui);
        ui.separator();
        egui::CollapsingHeader::new("Keys and mouse")
            .default_open(true)
            .show(ui, |ui| {
                ui.label(
                    "Space: play/pause · Right arrow or S: step · R: reset\n\
                     Left drag: attract · Right drag: repel\n\
                     Shift + drag: pour fluid · Ctrl + drag: erase\n\
                     Grid scenes: left drag on an obstacle: move it (while running)\n\
                     Alt + drag: paint walls · Alt + right drag: erase painted walls\n\
                     Shift / Ctrl + drag: add / remove smoke",
                );
                let size = self.state.scene.domain.max().max_element();
                let mut r = self.settings.tool_radius * size;
                if ui
                    .add(
                        egui::Slider::new(&mut r, 0.005 * size..=0.5 * size)
                            .logarithmic(true)
                            .text("tool radius [m]"),
                    )
                    .changed()
                {
                    self.settings.tool_radius = r / size;
                }
                ui.add(
                    egui::Slider::new(&mut self.settings.tool_strength, 1.0..=2000.0)
                        .logarithmic(true)
                        .text("tool strength [m/s²]"),
                )
                .on_hover_text("Peak acceleration of the attract/repel tool at its centre.");
            });
        ui.separator();
        self.display_section(ui);
        ui.separator();
        self.parameter_section(ui);
        ui.separator();
        self.stats_section(ui);
    }

    fn scene_section(&mut self, ui: &mut egui::Ui) {
        ui.heading("Scene");
        let mut pick = None;
        egui::ComboBox::from_id_salt("builtin")
            .selected_text(self.state.scene.name.clone())
            .show_ui(ui, |ui| {
                for (name, desc) in Scene::builtins() {
                    if ui
                        .selectable_label(self.state.source == name, name)
                        .on_hover_text(desc)
                        .clicked()
                    {
                        pick = Some(name.to_string());
                    }
                }
            });
        if !self.state.scene.description.is_empty() {
            ui.label(egui::RichText::new(&self.state.scene.description).small());
        }
        ui.horizontal(|ui| {
            let edit = ui
                .add(
                    egui::TextEdit::singleline(&mut self.open_text)
                        .hint_text(OPEN_HINT)
                        .desired_width(200.0),
                )
                .on_hover_text(
                    "Enter or Open starts it. At a launch without a scene, the window starts \
                 the default one and this field holds the last session's scene.",
                );
            let enter = edit.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
            if ui.button("Open").clicked() || enter {
                pick = Some(self.open_text.clone());
            }
        });
        if let Some(spec) = pick {
            match self.state.load(&spec) {
                Ok(()) => {
                    self.open_text = spec;
                    self.notice = None;
                }
                Err(e) => self.notice = Some(e),
            }
        }
        self.paste_section(ui);
        #[cfg(not(target_arch = "wasm32"))]
        ui.horizontal(|ui| {
            ui.add(egui::TextEdit::singleline(&mut self.settings.save_path).desired_width(200.0));
            if ui
                .button("Save")
                .on_hover_text("Write the current scene as TOML; `flot run FILE` reproduces it.")
                .clicked()
            {
                let path = std::path::PathBuf::from(self.settings.save_path.trim());
                self.notice = Some(match self.state.save(&path) {
                    Ok(()) => format!("saved {}", path.display()),
                    Err(e) => e,
                });
            }
        });
        if ui
            .button("Reset to defaults")
            .on_hover_text("Back to the scene as loaded, every parameter restored.")
            .clicked()
        {
            self.state.reset_defaults();
        }
        if let Some(n) = &self.notice {
            ui.label(n);
        }
    }

    /// A scene as TOML text: pasted in and started, or the current one
    /// written out to copy (the page's way to open and save scenes).
    fn paste_section(&mut self, ui: &mut egui::Ui) {
        egui::CollapsingHeader::new("Scene as TOML")
            .id_salt("paste")
            .show(ui, |ui| {
                ui.add(
                    egui::TextEdit::multiline(&mut self.paste_text)
                        .code_editor()
                        .hint_text("paste a scene file here")
                        .desired_rows(8)
                        .desired_width(f32::INFINITY),
                );
                ui.horizontal(|ui| {
                    if ui
                        .button("Start it")
                        .on_hover_text("Start the scene written above.")
                        .clicked()
                    {
                        self.notice = self.state.load_toml(&self.paste_text).err();
                        if self.notice.is_none() {
                            // The scene came from no name or file.
                            self.open_text.clear();
                        }
                    }
                    if ui
                        .button("Show current")
                        .on_hover_text(
                            "Write the current scene above, every default filled, to copy.",
                        )
                        .clicked()
                    {
                        self.paste_text = self.state.scene.to_toml();
                    }
                    if ui
                        .button("Copy")
                        .on_hover_text("Copy the text above to the clipboard.")
                        .clicked()
                    {
                        ui.ctx().copy_text(self.paste_text.clone());
                    }
                });
            });
    }

    fn display_section(&mut self, ui: &mut egui::Ui) {
        ui.heading("Display");
        // Grid scenes colour cells, particle scenes particles; each keeps its
        // own choice, so switching scenes does not lose the other.
        let grid = self.state.sim.grid().is_some();
        let particles = self.state.sim.particles().is_some();
        let changed = if !particles {
            choice_combo(
                ui,
                "colour",
                &mut self.settings.grid_color,
                &GridField::ALL,
                |f| f.label(),
            )
        } else if grid && self.settings.flip_cells {
            // FLIP: the cells of its MAC grid instead of the particles.
            let toggled = ui
                .checkbox(&mut self.settings.flip_cells, "grid cells")
                .changed();
            toggled
                | choice_combo(
                    ui,
                    "cell colour",
                    &mut self.settings.flip_cell_color,
                    &GridField::FLIP,
                    |f| f.label(),
                )
        } else {
            let toggled = grid
                && ui
                    .checkbox(&mut self.settings.flip_cells, "grid cells")
                    .changed();
            toggled
                | choice_combo(
                    ui,
                    "colour",
                    &mut self.settings.color,
                    &ColorField::ALL,
                    |f| f.label(),
                )
        };
        if changed {
            self.settings.range = ColorRange::Auto;
        }
        let mut auto = matches!(self.settings.range, ColorRange::Auto);
        if ui.checkbox(&mut auto, "automatic range").changed() {
            self.settings.range = if auto {
                ColorRange::Auto
            } else {
                let (min, max) = self.legend.map(|l| (l.min, l.max)).unwrap_or((0.0, 1.0));
                ColorRange::Fixed { min, max }
            };
        }
        if let ColorRange::Fixed { min, max } = &mut self.settings.range {
            ui.horizontal(|ui| {
                let speed = ((*max - *min).abs() * 0.01).max(1e-6);
                ui.add(egui::DragValue::new(min).speed(speed).prefix("min "));
                ui.add(egui::DragValue::new(max).speed(speed).prefix("max "));
            });
            if *max <= *min {
                *max = *min + 1e-6 * min.abs().max(1.0);
            }
        }
        if grid {
            ui.checkbox(&mut self.settings.streamlines, "streamlines")
                .on_hover_text(
                    "Lines traced through the velocity field from an even lattice of seeds.",
                );
        } else {
            ui.add(
                egui::Slider::new(&mut self.settings.radius_factor, 0.2..=1.5)
                    .text("disc radius / Δx"),
            );
        }
        ui.checkbox(&mut self.settings.log_plots, "log scale in plots")
            .on_hover_text(
                "Kinetic energy and density error on a logarithmic axis, so that a violent \
                 start does not flatten the rest of the run (values ≤ 0 are left out).",
            );
        let mut capped = self.settings.frame_cap.is_some();
        ui.horizontal(|ui| {
            let toggled = ui
                .checkbox(&mut capped, "frame cap")
                .on_hover_text(
                    "Draw at most this many frames per second. Without a GPU the window is \
                     drawn on the CPU, which the solver then lacks: a lower cap lets a large \
                     scene run faster.",
                )
                .changed();
            if toggled {
                self.settings.frame_cap = capped.then_some(DEFAULT_FRAME_CAP);
            }
            if let Some(cap) = &mut self.settings.frame_cap {
                ui.add(
                    egui::Slider::new(cap, FRAME_CAP)
                        .logarithmic(true)
                        .suffix(" FPS"),
                );
            }
        });
    }

    fn parameter_section(&mut self, ui: &mut egui::Ui) {
        ui.heading("Parameters");
        if let Some(m) = &self.state.message {
            ui.colored_label(Color32::from_rgb(255, 130, 110), m);
        }
        if super::state::solver_spacing(&self.state.scene).is_some() {
            self.particle_count_row(ui);
        }

        let domain = self.state.scene.domain;
        for change in self.param_rows(ui, "domain", Domain::specs(), &domain) {
            if let Change::Set(i, v) = change {
                let mut d = domain;
                (Domain::specs()[i].set)(&mut d, v);
                let _ = self.state.set_box_size(d.width, d.height);
            }
        }

        ui.horizontal(|ui| {
            // Range as validated by the core (|g| ≤ 1000 m/s² per component).
            let mut g = self.state.scene.gravity;
            let a = ui.add(
                egui::DragValue::new(&mut g[0])
                    .range(-1000.0..=1000.0)
                    .speed(0.05)
                    .prefix("x "),
            );
            let b = ui.add(
                egui::DragValue::new(&mut g[1])
                    .range(-1000.0..=1000.0)
                    .speed(0.05)
                    .prefix("y "),
            );
            ui.label("gravity [m/s²]")
                .on_hover_text("Gravity vector; each component within ±1000 m/s².");
            if a.changed() || b.changed() {
                let _ = self.state.edit(|s| s.gravity = g);
            }
        });

        let run = self.state.scene.run;
        for change in self.param_rows(ui, "run", RunParams::specs(), &run) {
            let _ = self
                .state
                .edit(|s| apply(RunParams::specs(), &mut s.run, &change));
        }

        // Solver parameters: one arm per solver family.
        match &self.state.scene.solver {
            SolverConfig::Sph(p) => {
                ui.label(egui::RichText::new("SPH solver").strong());
                let p = p.clone();
                // The solver's choices (each rebuilds the scene).
                let mut q = p.clone();
                let mut changed = choice_combo(
                    ui,
                    "pressure solver",
                    &mut q.method,
                    &[SphMethod::Wcsph, SphMethod::Dfsph],
                    |m| match m {
                        SphMethod::Wcsph => "WCSPH (Tait)",
                        SphMethod::Dfsph => "DFSPH (incompressible)",
                    },
                );
                changed |= choice_combo(
                    ui,
                    "kernel",
                    &mut q.kernel,
                    &KernelKind::ALL,
                    KernelKind::label,
                );
                changed |= choice_combo(
                    ui,
                    "walls",
                    &mut q.walls,
                    &[WallMode::Particles, WallMode::Clamp],
                    |w| match w {
                        WallMode::Particles => "wall particles",
                        WallMode::Clamp => "clamp and reflect",
                    },
                );
                changed |= choice_combo(
                    ui,
                    "negative pressure",
                    &mut q.negative_pressure,
                    &[NegativePressure::Clamp, NegativePressure::Allow],
                    |n| match n {
                        NegativePressure::Clamp => "clamped to 0",
                        NegativePressure::Allow => "allowed",
                    },
                );
                changed |= choice_combo(
                    ui,
                    "density",
                    &mut q.density_method,
                    &[DensityMethod::Summation, DensityMethod::Continuity],
                    |d| match d {
                        DensityMethod::Summation => "summation (Monaghan 1992)",
                        DensityMethod::Continuity => "continuity + δ-SPH (faster)",
                    },
                );
                changed |= choice_combo(
                    ui,
                    "wall velocity",
                    &mut q.wall_velocity,
                    &[WallVelocity::Zero, WallVelocity::Extrapolated],
                    |v| match v {
                        WallVelocity::Zero => "zero (walls at rest)",
                        WallVelocity::Extrapolated => "extrapolated (Adami 2012)",
                    },
                );
                changed |= ui
                    .checkbox(&mut q.periodic_x, "periodic in x")
                    .on_hover_text("Left and right edges wrap (WCSPH; no side walls).")
                    .changed();
                if changed {
                    let _ = self.state.edit(|s| s.solver = SolverConfig::Sph(q));
                }
                for change in self.param_rows(ui, "solver", SphParams::specs(), &p) {
                    let _ = self.state.edit(|s| {
                        if let SolverConfig::Sph(q) = &mut s.solver {
                            apply(SphParams::specs(), q, &change);
                        }
                    });
                }
                ui.label(
                    egui::RichText::new(format!(
                        "h = {:.4} m · stiffness B = {:.3e} Pa",
                        p.support_radius(),
                        p.stiffness()
                    ))
                    .small(),
                );
            }
            SolverConfig::Grid(p) => {
                ui.label(egui::RichText::new("Grid solver").strong());
                let p = p.clone();
                for change in self.param_rows(ui, "solver", GridParams::specs(), &p) {
                    let _ = self.state.edit(|s| {
                        if let SolverConfig::Grid(q) = &mut s.solver {
                            apply(GridParams::specs(), q, &change);
                        }
                    });
                }
                let (nx, ny) = p.cells(&self.state.scene.domain);
                ui.label(egui::RichText::new(format!("{nx} × {ny} cells")).small());
            }
            SolverConfig::Flip(p) => {
                ui.label(egui::RichText::new("FLIP solver").strong());
                let p = p.clone();
                for change in self.param_rows(ui, "solver", FlipParams::specs(), &p) {
                    let _ = self.state.edit(|s| {
                        if let SolverConfig::Flip(q) = &mut s.solver {
                            apply(FlipParams::specs(), q, &change);
                        }
                    });
                }
            }
        }
    }

    /// Particle count: scales the spacing (and h with it); rebuilds.
    fn particle_count_row(&mut self, ui: &mut egui::Ui) {
        let n = self.state.initial_particle_count();
        let spec = ParamSpec::<f64> {
            key: "particles",
            label: "particle count",
            unit: "",
            doc: "Particles at start; sets the particle spacing Δx (and h = ratio·Δx). Rebuilds the scene.",
            min: 1.0,
            max: flot::scene::MAX_PARTICLES as f64,
            log: true,
            integer: true,
            get: |v| Some(*v),
            set: |v, x| *v = x,
        };
        if let Some(Change::Set(_, v)) = self
            .param_rows(ui, "", std::slice::from_ref(&spec), &n)
            .pop()
        {
            let _ = self.state.set_particle_count(v);
        }
        ui.label(
            egui::RichText::new(format!("now {} particles", self.state.particle_count())).small(),
        );
    }

    /// One slider per schema entry; returns the changes to apply.
    fn param_rows<T: serde::Serialize + serde::de::DeserializeOwned>(
        &mut self,
        ui: &mut egui::Ui,
        table: &str,
        specs: &[ParamSpec<T>],
        value: &T,
    ) -> Vec<Change> {
        let mut changes = Vec::new();
        for (i, spec) in specs.iter().enumerate() {
            let path = flot::params::join(table, spec.key);
            let deferred = REBUILDS.contains(&path.as_str());
            let tip = format!(
                "{}\n{} ..= {} {}\n`{}`{}",
                spec.doc,
                format_number(spec.min, 7),
                format_number(spec.max, 7),
                spec.unit,
                if path.is_empty() { spec.key } else { &path },
                if deferred {
                    "\nChanging it rebuilds the scene."
                } else {
                    ""
                }
            );
            let text = if spec.unit.is_empty() {
                spec.label.to_string()
            } else {
                format!("{} [{}]", spec.label, spec.unit)
            };
            ui.horizontal(|ui| match (spec.get)(value) {
                None => {
                    ui.label(format!("{text}: auto")).on_hover_text(&tip);
                    if ui.small_button("set").on_hover_text(&tip).clicked() {
                        changes.push(Change::Set(i, default_for(spec)));
                    }
                }
                Some(current) => {
                    let pending = match &self.pending {
                        Some((k, v)) if *k == path => *v,
                        _ => current,
                    };
                    let mut v = pending;
                    let log = spec.log || (spec.min == 0.0 && spec.max >= 100.0);
                    let mut slider = egui::Slider::new(&mut v, spec.min..=spec.max)
                        .logarithmic(log)
                        .text(text)
                        .clamping(egui::SliderClamping::Always);
                    if spec.min == 0.0 {
                        slider = slider.smallest_positive(1e-7);
                    }
                    if spec.integer {
                        slider = slider.integer();
                    } else {
                        // egui's own digits show a zero next to 1e-7 as
                        // "0.0000000" and 1e-6 as "0.0000010".
                        slider = slider.custom_formatter(|v, _| format_number(v, 4));
                    }
                    let r = ui.add(slider).on_hover_text(&tip);
                    if deferred {
                        if r.dragged() && r.changed() {
                            self.pending = Some((rebuild_key(&path), v));
                        } else if r.drag_stopped() || (r.changed() && !r.dragged()) {
                            self.pending = None;
                            changes.push(Change::Set(i, v));
                        }
                    } else if r.changed() {
                        changes.push(Change::Set(i, v));
                    }
                    if is_optional(spec, value)
                        && ui
                            .small_button("auto")
                            .on_hover_text("Back to the automatic value.")
                            .clicked()
                    {
                        changes.push(Change::Unset(i));
                    }
                }
            });
        }
        changes
    }

    fn stats_section(&mut self, ui: &mut egui::Ui) {
        egui::CollapsingHeader::new("Stats")
            .default_open(true)
            .show(ui, |ui| {
                let d = self.state.diagnostics();
                let r = &self.state.report;
                egui::Grid::new("stats").num_columns(2).show(ui, |ui| {
                    let mut row = |k: &str, v: String| {
                        ui.label(k);
                        ui.label(v);
                        ui.end_row();
                    };
                    row(
                        "frame rate",
                        format!("{:.1} FPS", 1.0 / self.frame_seconds.max(1e-6)),
                    );
                    row("frame time", format!("{:.2} ms", 1e3 * self.frame_seconds));
                    if let Some(cpu) = self.cpu_seconds {
                        // UI, tessellation and GPU submission, not the buffer swap.
                        row("frame CPU", format!("{:.2} ms", 1e3 * cpu));
                    }
                    row("rasterise", format!("{:.2} ms", 1e3 * self.raster_seconds));
                    row("steps/s", format!("{:.0}", self.state.steps_per_second));
                    row(
                        "steps this frame",
                        format!("{} in {:.1} ms", r.steps, 1e3 * r.step_seconds),
                    );
                    row(
                        "speed",
                        format!(
                            "{} of ×{} real time",
                            percent(self.state.speed_ratio),
                            self.state.scene.run.time_scale
                        ),
                    );
                    row("time", format!("{:.4} s", d.time));
                    row("dt", format!("{} s", format_number(d.dt, 3)));
                    row("particles", format!("{}", d.particles));
                    // SPH counts its neighbours (from the start); grids have none.
                    if d.neighbours_per_particle > 0.0 {
                        row(
                            "neighbours",
                            format!("{:.1} per particle", d.neighbours_per_particle),
                        );
                    }
                    row(
                        "max density error",
                        format!("{:.3}%", 100.0 * d.max_density_error),
                    );
                    row(
                        "mean density error",
                        format!("{:.3}%", 100.0 * d.mean_density_error),
                    );
                    row("max speed", format!("{:.3} m/s", d.max_speed));
                    row("kinetic energy", format!("{:.4} J/m", d.kinetic_energy));
                    for (name, s) in &r.phases {
                        row(&format!("  {name}"), format!("{:.3} ms/step", 1e3 * s));
                    }
                });
            });
    }
}

/// Whether an optional field (schema `get` may return `None`) can be unset:
/// true when unsetting it through serde gives `None`.
fn is_optional<T: serde::Serialize + serde::de::DeserializeOwned>(
    spec: &ParamSpec<T>,
    value: &T,
) -> bool {
    unset(spec, value).is_some_and(|v| (spec.get)(&v).is_none())
}

/// `value` with the field of `spec` removed (its default restored), via serde.
fn unset<T: serde::Serialize + serde::de::DeserializeOwned>(
    spec: &ParamSpec<T>,
    value: &T,
) -> Option<T> {
    let mut t = toml::Table::try_from(value).ok()?;
    t.remove(spec.key)?;
    toml::Value::Table(t).try_into().ok()
}

fn apply<T: serde::Serialize + serde::de::DeserializeOwned>(
    specs: &[ParamSpec<T>],
    target: &mut T,
    change: &Change,
) {
    match *change {
        Change::Set(i, v) => (specs[i].set)(target, v.clamp(specs[i].min, specs[i].max)),
        Change::Unset(i) => {
            if let Some(t) = unset(&specs[i], target) {
                *target = t;
            }
        }
    }
}

/// A starting value for an unset optional parameter: the geometric mean of a
/// logarithmic range, the middle of a linear one.
fn default_for<T>(spec: &ParamSpec<T>) -> f64 {
    if spec.log && spec.min > 0.0 {
        (spec.min * spec.max).sqrt()
    } else {
        0.5 * (spec.min + spec.max)
    }
}

/// The static name of a rebuilding parameter's path.
fn rebuild_key(path: &str) -> &'static str {
    REBUILDS
        .iter()
        .find(|k| **k == path)
        .copied()
        .unwrap_or("?")
}

/// A menu labelled `title` over the choices `all`; returns whether the choice changed.
fn choice_combo<F: Copy + PartialEq>(
    ui: &mut egui::Ui,
    title: &str,
    value: &mut F,
    all: &[F],
    label: impl Fn(F) -> &'static str,
) -> bool {
    let mut changed = false;
    egui::ComboBox::from_label(title)
        .selected_text(label(*value))
        .show_ui(ui, |ui| {
            for &f in all {
                changed |= ui.selectable_value(value, f, label(f)).changed();
            }
        });
    changed
}
