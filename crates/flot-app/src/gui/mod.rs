//! The interactive window (eframe/egui), natively or in a web page.
//!
//! * [`state`] — the model (scene, simulation, frame budget, mouse tools), no widgets;
//! * [`app`] — the eframe app: settings, shortcuts, layout;
//! * `canvas`, `panel`, `plots` — the widgets;
//! * `validation` — live comparison with published data (dam break, cavity);
//! * `web` — the page's entry point (wasm32 only).

pub mod app;
mod canvas;
mod panel;
mod plots;
pub mod state;
// Unused in a page, which steps within the frame.
#[cfg_attr(target_arch = "wasm32", allow(dead_code))]
mod stepper;
#[cfg(test)]
mod tests;
mod validation;
#[cfg(target_arch = "wasm32")]
pub mod web;

use app::{FlotApp, Settings};
use flot::Scene;
use state::AppState;

/// How the window starts: `flot open`'s flags.
#[derive(Debug, Clone, Copy, Default)]
pub struct Launch {
    /// Start paused.
    pub paused: bool,
    /// The frame cap to start with (frames per second, within
    /// [`app::FRAME_CAP`]), replacing the stored one; `None` keeps it.
    pub frame_cap: Option<u32>,
}

/// The app on `scene`, or, when `None`, on the default scene (the dam break)
/// with the scene of the last session ready in the picker's path field,
/// started as `launch` says. Settings come from eframe's storage (a file
/// natively, the browser's local storage on the web).
fn create_app(
    cc: &eframe::CreationContext<'_>,
    scene: Option<(Scene, String)>,
    launch: Launch,
) -> Result<FlotApp, flot::SceneError> {
    let mut settings: Settings = cc
        .storage
        .and_then(|s| eframe::get_value(s, eframe::APP_KEY))
        .unwrap_or_default();
    if launch.frame_cap.is_some() {
        settings.frame_cap = launch.frame_cap;
    }
    let last_scene = settings.last_scene.clone();
    let (mut state, reopen) = match scene {
        Some((scene, source)) => (AppState::new(scene, source)?, None),
        None => (
            Scene::builtin(flot::scene::DEFAULT_SCENE)
                .and_then(|s| AppState::new(s, flot::scene::DEFAULT_SCENE))?,
            Some(last_scene),
        ),
    };
    state.paused = launch.paused;
    // A page has no threads to spare: there the steps stay within the frame.
    #[cfg(not(target_arch = "wasm32"))]
    state.step_on_worker();
    let mut app = FlotApp::new(state, settings);
    if let Some(last) = reopen {
        app.open_text = last;
    }
    Ok(app)
}

/// Opens the window on `scene` (see [`create_app`]).
#[cfg(not(target_arch = "wasm32"))]
pub fn run_app(scene: Option<(Scene, String)>, launch: Launch) -> anyhow::Result<()> {
    use anyhow::Context;
    use eframe::egui;
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("flot")
            .with_inner_size([1280.0, 800.0])
            .with_min_inner_size([480.0, 320.0]),
        // eframe's dithering adds noise to every pixel in the shader; the
        // canvas's colours are 8-bit already, and a software OpenGL driver
        // (llvmpipe) pays for it on the CPU: 27–30 → 32–35 FPS at 100k.
        dithering: false,
        ..Default::default()
    };
    let mut failure = None;
    let result = eframe::run_native(
        "flot",
        options,
        Box::new(|cc| match create_app(cc, scene, launch) {
            Ok(app) => Ok(Box::new(app)),
            Err(e) => {
                failure = Some(e.to_string());
                Err(e.into())
            }
        }),
    );
    if let Some(f) = failure {
        anyhow::bail!("cannot start the scene: {f}");
    }
    result
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("the window could not be opened (is a display available?)")
}
