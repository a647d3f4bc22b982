//! The eframe application: persisted settings, keyboard shortcuts, layout.

use super::state::AppState;
use crate::render::grid::GridField;
use crate::render::{ColorField, ColorRange, Image};
use eframe::egui;
use serde::{Deserialize, Serialize};
use web_time::Instant;

/// Most wall-clock time spent stepping per displayed frame (s), so the UI
/// stays responsive whatever the scene costs.
pub const STEP_BUDGET: f64 = 0.012;

/// The frame caps the Display panel offers (frames per second).
pub const FRAME_CAP: std::ops::RangeInclusive<u32> = 5..=240;

/// The cap the Display panel starts from when it is turned on (frames per second).
pub const DEFAULT_FRAME_CAP: u32 = 30;

/// Settings kept between sessions (eframe storage).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Settings {
    /// Last scene opened: built-in name or file path.
    pub last_scene: String,
    /// Field that colours the particles.
    pub color: ColorField,
    /// Field that colours the cells of grid scenes.
    pub grid_color: GridField,
    /// Whether streamlines are drawn over grid scenes.
    pub streamlines: bool,
    /// FLIP scenes: draw the grid cells instead of the particles.
    pub flip_cells: bool,
    /// Field that colours the cells of FLIP scenes.
    pub flip_cell_color: GridField,
    /// Colour range.
    pub range: ColorRange,
    /// Disc radius over particle spacing.
    pub radius_factor: f32,
    /// Whether the side panel is shown.
    pub show_panel: bool,
    /// Whether the plots are shown.
    pub show_plots: bool,
    /// Kinetic energy and density error on a logarithmic axis.
    pub log_plots: bool,
    /// Mouse tool radius as a fraction of the box's larger side.
    pub tool_radius: f32,
    /// Mouse tool peak acceleration (m/s²).
    pub tool_strength: f32,
    /// Where "save scene" writes.
    pub save_path: String,
    /// Most frames per second the window draws (within [`FRAME_CAP`]); `None`:
    /// as many as the display takes. Without a GPU the drawing is done on the
    /// CPU and takes it from the solver: at 100k particles under software
    /// OpenGL on two cores, a cap of 20 FPS let the solver reach 1.6–1.9 times
    /// the simulated time of an uncapped window (41–42 FPS) in the same 26 s,
    /// 30 FPS 1.2–1.3 times.
    pub frame_cap: Option<u32>,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            last_scene: flot::scene::DEFAULT_SCENE.to_string(),
            color: ColorField::Speed,
            grid_color: GridField::Speed,
            streamlines: false,
            flip_cells: false,
            flip_cell_color: GridField::ParticleDensity,
            range: ColorRange::Auto,
            radius_factor: 0.6,
            show_panel: true,
            show_plots: true,
            log_plots: false,
            tool_radius: 0.06,
            tool_strength: 60.0,
            save_path: "scene.toml".to_string(),
            frame_cap: None,
        }
    }
}

/// The application: model, settings and the canvas's cached buffers.
pub struct FlotApp {
    /// Simulation and scene.
    pub state: AppState,
    /// Persisted settings.
    pub settings: Settings,
    /// Text of the scene picker's path field.
    pub(super) open_text: String,
    /// Text of the "scene as TOML" box.
    pub(super) paste_text: String,
    /// Pending value of a slider whose change rebuilds the scene, by key.
    pub(super) pending: Option<(&'static str, f64)>,
    /// Feedback of the last save/open.
    pub(super) notice: Option<String>,
    pub(super) image: Image,
    pub(super) texture: Option<egui::TextureHandle>,
    /// What the texture shows: (pixel size, style, streamlines on, state generation).
    pub(super) drawn: Option<([usize; 2], crate::render::RenderStyle, bool, u64)>,
    /// Streamlines traced with the picture (world coordinates, m).
    pub(super) streamlines: Vec<Vec<flot::Vec2>>,
    /// Re-rasterise every frame even when nothing changed (`FLOT_FPS_LOG=raster`,
    /// to measure the worst case).
    pub(super) force_raster: bool,
    pub(super) legend: Option<crate::render::Legend>,
    pub(super) raster_seconds: f64,
    /// Smoothed wall-clock interval between frames (s).
    pub(super) frame_seconds: f64,
    /// CPU time of the previous frame as eframe measures it: our UI code,
    /// tessellation and GPU submission, not the wait for the buffer swap.
    pub(super) cpu_seconds: Option<f64>,
    /// Where the canvas was drawn last frame (points).
    pub(super) canvas_rect: Option<egui::Rect>,
    last_frame: Option<Instant>,
    fps_log: Option<FpsLog>,
    /// Fixed frame interval (tests); `None`: measured wall-clock time.
    pub fixed_dt: Option<f64>,
}

/// Frame time log printed to stderr once a second (`FLOT_FPS_LOG=1`).
struct FpsLog {
    start: Instant,
    frames: u32,
    raster: f64,
    ui: f64,
    cpu: f64,
}

impl FlotApp {
    /// An app on `state` with `settings`.
    pub fn new(state: AppState, settings: Settings) -> Self {
        let fps_log = std::env::var_os("FLOT_FPS_LOG").map(|_| FpsLog {
            start: Instant::now(),
            frames: 0,
            raster: 0.0,
            ui: 0.0,
            cpu: 0.0,
        });
        FlotApp {
            open_text: state.source.clone(),
            paste_text: String::new(),
            state,
            settings,
            pending: None,
            notice: None,
            image: Image::new(1, 1, crate::render::BACKGROUND),
            texture: None,
            drawn: None,
            streamlines: Vec::new(),
            force_raster: std::env::var("FLOT_FPS_LOG").is_ok_and(|v| v == "raster"),
            legend: None,
            raster_seconds: 0.0,
            frame_seconds: 1.0 / 60.0,
            cpu_seconds: None,
            canvas_rect: None,
            last_frame: None,
            fps_log,
            fixed_dt: None,
        }
    }

    /// Draws the whole window into `ui` and advances the simulation by one frame.
    pub fn show(&mut self, ui: &mut egui::Ui) {
        let now = Instant::now();
        let dt = match (self.fixed_dt, self.last_frame) {
            (Some(dt), _) => dt,
            (None, Some(last)) => now.duration_since(last).as_secs_f64(),
            (None, None) => 1.0 / 60.0,
        };
        self.last_frame = Some(now);
        self.frame_seconds = 0.9 * self.frame_seconds + 0.1 * dt;
        self.shortcuts(ui);

        egui::Panel::top("toolbar").show(ui, |ui| self.toolbar(ui));
        if self.settings.show_panel {
            egui::Panel::left("parameters")
                .resizable(true)
                .default_size(330.0)
                .show(ui, |ui| {
                    egui::ScrollArea::vertical().show(ui, |ui| self.panel(ui));
                });
        }
        if self.settings.show_plots {
            egui::Panel::bottom("plots")
                .resizable(true)
                .default_size(150.0)
                .show(ui, |ui| self.plots(ui));
        }
        // No fill and no margin: the canvas's picture covers the panel, and
        // with a software OpenGL driver every pixel painted twice costs a frame
        // rate (llvmpipe shades each one on the CPU).
        egui::CentralPanel::default()
            .frame(egui::Frame::NONE)
            .show(ui, |ui| {
                // The mouse tool applies to the steps of this frame.
                self.canvas(ui);
            });
        let budget = if self.fixed_dt.is_some() {
            f64::INFINITY
        } else {
            STEP_BUDGET
        };
        self.state.advance_frame(dt, budget);
        self.log_fps(now.elapsed().as_secs_f64());
        if !self.state.paused || self.fps_log.is_some() {
            match repaint_delay(self.settings.frame_cap, now.elapsed()) {
                None => ui.ctx().request_repaint(),
                Some(delay) => ui.ctx().request_repaint_after(delay),
            }
        }
    }

    fn shortcuts(&mut self, ui: &egui::Ui) {
        if ui.ctx().egui_wants_keyboard_input() {
            return;
        }
        let (space, step, reset) = ui.input(|i| {
            (
                i.key_pressed(egui::Key::Space),
                i.key_pressed(egui::Key::ArrowRight) || i.key_pressed(egui::Key::S),
                i.key_pressed(egui::Key::R),
            )
        });
        if space {
            self.toggle_pause();
        }
        if step {
            self.state.paused = true;
            self.state.step_once();
        }
        if reset {
            self.state.reset();
        }
    }

    pub(super) fn toggle_pause(&mut self) {
        if self.state.failure.is_none() {
            self.state.paused = !self.state.paused;
        }
    }

    fn log_fps(&mut self, ui_seconds: f64) {
        let raster = self.raster_seconds;
        let cpu = self.cpu_seconds.unwrap_or(0.0);
        let n = self.state.particle_count();
        let Some(log) = self.fps_log.as_mut() else {
            return;
        };
        log.frames += 1;
        log.raster += raster;
        log.ui += ui_seconds;
        log.cpu += cpu;
        let elapsed = log.start.elapsed().as_secs_f64();
        if elapsed >= 1.0 {
            eprintln!(
                "fps {:.1}  frame {:.2} ms  cpu {:.2} ms  app+sim {:.2} ms  raster {:.2} ms  particles {n}  paused {}",
                log.frames as f64 / elapsed,
                1e3 * elapsed / log.frames as f64,
                1e3 * log.cpu / log.frames as f64,
                1e3 * log.ui / log.frames as f64,
                1e3 * log.raster / log.frames as f64,
                self.state.paused
            );
            log.start = Instant::now();
            log.frames = 0;
            log.raster = 0.0;
            log.ui = 0.0;
            log.cpu = 0.0;
        }
    }
}

impl eframe::App for FlotApp {
    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        self.cpu_seconds = frame.info().cpu_usage.map(f64::from);
        self.show(ui);
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        self.settings.last_scene = self.state.source.clone();
        eframe::set_value(storage, eframe::APP_KEY, &self.settings);
    }
}

/// How long after a frame that took `spent` the next one is drawn under the
/// frame cap `cap` (clamped into [`FRAME_CAP`]): what is left of the capped
/// interval; `None` without a cap (at once).
pub fn repaint_delay(cap: Option<u32>, spent: std::time::Duration) -> Option<std::time::Duration> {
    let fps = cap?.clamp(*FRAME_CAP.start(), *FRAME_CAP.end());
    Some(std::time::Duration::from_secs_f64(1.0 / f64::from(fps)).saturating_sub(spent))
}
