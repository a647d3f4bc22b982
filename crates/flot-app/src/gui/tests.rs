//! App tests: parameters through the model and through the panel's widgets,
//! mouse interaction and keys through an egui_kittest harness driving the real
//! widgets, and wgpu snapshots of the window (Mesa lavapipe when headless).

use super::app::{FlotApp, Settings};
use super::state::AppState;
use eframe::egui::{self, Event, Modifiers, PointerButton, Pos2};
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use flot::diagnostics::Diagnostics;
use flot::scene::SolverConfig;
use flot::{Scene, Vec2};

fn small_dam() -> Scene {
    let mut s = Scene::builtin("dam-break").expect("built-in");
    s.set_path("solver.spacing", "0.04").expect("valid");
    s
}

#[test]
fn viscosity_and_particle_count_change_the_simulation() {
    let mut st = AppState::new(small_dam(), "dam-break").expect("valid");
    for _ in 0..5 {
        st.step_once();
    }
    let t = st.sim.time();
    st.edit(|s| s.set_path("solver.viscosity", "0.05").expect("in range"))
        .expect("accepted");
    let SolverConfig::Sph(p) = &st.sim.scene().solver else {
        panic!("an SPH scene");
    };
    assert_eq!(
        p.viscosity, 0.05,
        "the simulation runs with the new viscosity"
    );
    assert_eq!(
        st.sim.time(),
        t,
        "a viscosity change applies live, no restart"
    );

    let n = st.particle_count();
    st.set_particle_count(4.0 * n as f64).expect("accepted");
    let m = st.particle_count();
    assert!(
        (m as f64 / n as f64 - 4.0).abs() < 0.3,
        "{n} → {m} particles, asked ×4"
    );
    assert_eq!(st.sim.time(), 0.0, "a particle count change rebuilds");

    st.set_box_size(3.0, 2.0).expect("accepted");
    assert_eq!(st.sim.scene().domain.width, 3.0);
    assert!(st.sim.scene().blocks[0].width <= 3.0);

    // A refused edit names the problem and changes nothing.
    let before = st.scene.clone();
    assert!(st.edit(|s| s.domain.width = -1.0).is_err());
    assert_eq!(st.scene, before);
    assert!(st.message.is_some());

    st.reset_defaults();
    assert_eq!(st.scene, st.defaults);
}

/// The panel's method choice edits the solver directly (not through
/// `set_path`): the Courant number follows the method while it is the
/// method's default, and one the user set stays.
#[test]
fn method_choice_brings_its_default_courant_number() {
    let mut st = AppState::new(small_dam(), "dam-break").expect("valid");
    let set = |st: &mut AppState, m: flot::sph::SphMethod| {
        st.edit(|s| {
            if let SolverConfig::Sph(p) = &mut s.solver {
                p.method = m;
            }
        })
        .expect("accepted")
    };
    let cfl = |st: &AppState| match &st.sim.scene().solver {
        SolverConfig::Sph(p) => p.cfl.expect("resolved"),
        _ => panic!("an SPH scene"),
    };
    assert_eq!(cfl(&st), 0.3);
    set(&mut st, flot::sph::SphMethod::Dfsph);
    assert_eq!(cfl(&st), 0.4);
    set(&mut st, flot::sph::SphMethod::Wcsph);
    assert_eq!(cfl(&st), 0.3);
    st.edit(|s| s.set_path("solver.cfl", "0.2").expect("in range"))
        .expect("accepted");
    set(&mut st, flot::sph::SphMethod::Dfsph);
    assert_eq!(cfl(&st), 0.2);
}

#[test]
fn saved_scene_reloads_identically() {
    let mut st = AppState::new(small_dam(), "dam-break").expect("valid");
    st.edit(|s| s.set_path("solver.viscosity", "0.01").expect("in range"))
        .expect("accepted");
    let path = std::env::temp_dir().join(format!("flot-save-{}.toml", std::process::id()));
    st.save(&path).expect("written");
    let back = crate::cli::load_scene(path.to_str().expect("utf-8 path"), &[]).expect("loads");
    assert_eq!(back, st.scene);
    std::fs::remove_file(&path).expect("clean up");
    assert!(st.load("no-such-scene").is_err());
    assert!(st.load("hydrostatic").is_ok());
    assert_eq!(st.scene.name, "hydrostatic");
}

/// The page's way to open and save a scene: TOML text in the panel's box.
#[test]
fn pasted_scene_starts_and_bad_text_keeps_the_current_one() {
    let mut st = AppState::new(small_dam(), "dam-break").expect("valid");
    st.edit(|s| s.set_path("solver.viscosity", "0.01").expect("in range"))
        .expect("accepted");
    let edited = st.scene.clone();
    st.load("hydrostatic").expect("built-in");
    st.load_toml(&edited.to_toml()).expect("its own TOML loads");
    assert_eq!(st.scene, edited);
    assert_eq!(st.sim.scene(), &edited);
    let bad = edited
        .to_toml()
        .replacen("spacing = 0.04", "spacing = -1.0", 1);
    assert_ne!(bad, edited.to_toml());
    let err = st.load_toml(&bad).expect_err("refused");
    assert!(err.contains("spacing"), "{err}");
    assert_eq!(st.scene, edited, "the current scene stays");
}

/// The small dam break with a sound speed too low for it: 1% compression
/// is declared unstable within a few hundred steps.
fn unstable_dam() -> AppState {
    let mut s = small_dam();
    s.set_path("solver.sound_speed", "5").expect("in range");
    s.set_path("solver.max_density_ratio", "1.02")
        .expect("in range");
    AppState::new(s, "unstable").expect("valid")
}

#[test]
fn instability_pauses_with_a_message() {
    let mut st = unstable_dam();
    for _ in 0..200 {
        st.advance_frame(1.0 / 60.0, f64::INFINITY);
        if st.failure.is_some() {
            break;
        }
    }
    assert!(st.failure.is_some(), "1% compression is declared unstable");
    assert!(st.paused);
    st.reset();
    assert!(st.failure.is_none());
}

#[test]
fn settings_round_trip() {
    let s = Settings {
        color: crate::render::ColorField::DensityError,
        show_plots: false,
        frame_cap: Some(24),
        ..Settings::default()
    };
    let text = serde_json::to_string(&s).expect("serialises");
    let back: Settings = serde_json::from_str(&text).expect("parses");
    assert_eq!(back, s);
}

#[test]
fn frame_cap_delays_the_next_frame_by_what_is_left_of_its_interval() {
    use super::app::repaint_delay;
    use std::time::Duration;
    let ms = Duration::from_millis;
    assert_eq!(repaint_delay(None, ms(3)), None, "uncapped: at once");
    assert_eq!(repaint_delay(Some(20), ms(10)), Some(ms(40)));
    assert_eq!(
        repaint_delay(Some(20), ms(60)),
        Some(ms(0)),
        "a late frame: at once"
    );
    // A stored cap out of range is clamped, not divided by.
    assert_eq!(repaint_delay(Some(0), ms(0)), Some(ms(200)));
    let fastest = repaint_delay(Some(100_000), ms(0)).expect("capped");
    assert!(
        (fastest.as_secs_f64() - 1.0 / 240.0).abs() < 1e-9,
        "{fastest:?}"
    );
}

#[test]
fn frame_cap_checkbox_turns_the_cap_on_and_off() {
    let mut h = panel_harness(small_dam());
    h.step();
    assert_eq!(h.state().settings.frame_cap, None, "uncapped by default");
    h.get_by_label("frame cap").click();
    h.step();
    assert_eq!(
        h.state().settings.frame_cap,
        Some(super::app::DEFAULT_FRAME_CAP)
    );
    h.get_by_label("frame cap").click();
    h.step();
    assert_eq!(h.state().settings.frame_cap, None);
}

#[test]
fn a_capped_window_asks_for_its_next_frame_later_not_at_once() {
    let mut h = panel_harness(small_dam());
    // Running, but frames that ask for no simulated time: they take far less
    // than the capped interval, whose rest is then the delay.
    h.state_mut().fixed_dt = Some(0.0);
    let delay = |h: &Harness<'_, FlotApp>| {
        h.output().viewport_output[&egui::ViewportId::ROOT].repaint_delay
    };
    for _ in 0..3 {
        h.step();
    }
    assert_eq!(
        delay(&h),
        std::time::Duration::ZERO,
        "uncapped: the next frame at once"
    );
    // 5 FPS: 200 ms, less what the frame took. (egui serves an immediate
    // request twice, so the first capped frame still repaints at once.)
    h.state_mut().settings.frame_cap = Some(5);
    for _ in 0..3 {
        h.step();
    }
    let d = delay(&h).as_secs_f64();
    assert!(
        (0.1..=0.2).contains(&d),
        "capped at 5 FPS: the next frame after {d} s"
    );
}

/// A resting fluid column without gravity; the cursor sits at its right edge.
fn harness() -> Harness<'static, FlotApp> {
    let mut s = small_dam();
    s.gravity = [0.0, 0.0];
    s.set_path("solver.sound_speed", "20").expect("in range");
    let state = AppState::new(s, "test").expect("valid");
    let mut app = FlotApp::new(state, Settings::default());
    app.fixed_dt = Some(1.0 / 60.0);
    app.settings.tool_radius = 0.1; // of the 5 m box: 0.5 m
    app.settings.show_plots = false;
    Harness::builder()
        .with_size(egui::vec2(1200.0, 800.0))
        .with_accessibility_check(false)
        .build_ui_state(|ui, app: &mut FlotApp| app.show(ui), app)
}

/// Screen position (points) of world point `p` in the last drawn canvas.
fn world_to_screen(app: &FlotApp, p: Vec2) -> Option<Pos2> {
    let rect = app.canvas_rect?;
    let s = super::canvas::canvas_view(rect, app.state.scene.domain.max()).to_screen(p);
    Some(Pos2::new(s.x, s.y))
}

/// Mean distance to `c` of the particles (by id) that start within `r` of it.
fn mean_distance(app: &FlotApp, ids: &[u32], c: Vec2) -> f32 {
    let p = app.state.sim.particles().expect("particles");
    let mut sum = 0.0;
    for i in 0..p.len() {
        if ids.contains(&p.id[i]) {
            sum += (p.position[i] - c).length();
        }
    }
    sum / ids.len() as f32
}

/// Ids of the particles within `radius` (m) of `at`.
fn ids_near(app: &FlotApp, at: Vec2, radius: f32) -> Vec<u32> {
    let p = app.state.sim.particles().expect("particles");
    (0..p.len())
        .filter(|&i| (p.position[i] - at).length() < radius)
        .map(|i| p.id[i])
        .collect()
}

fn drag_test(button: PointerButton) -> (f32, f32) {
    let mut h = harness();
    h.step();
    let cursor = Vec2::new(1.2, 1.0);
    let pos: Pos2 = world_to_screen(h.state(), cursor).expect("canvas drawn");
    let ids = ids_near(h.state(), cursor, 0.5);
    assert!(ids.len() > 20, "particles under the cursor");
    let before = mean_distance(h.state(), &ids, cursor);
    hold(&mut h, pos, button, Modifiers::NONE, 15);
    assert!(h.state().state.failure.is_none(), "stays stable");
    (before, mean_distance(h.state(), &ids, cursor))
}

/// Presses `button` at `pos` with `modifiers` held, keeps it down for
/// `frames` frames, then releases everything.
fn hold(
    h: &mut Harness<'_, FlotApp>,
    pos: Pos2,
    button: PointerButton,
    modifiers: Modifiers,
    frames: usize,
) {
    h.event(Event::ModifiersChanged(modifiers));
    h.event(Event::PointerMoved(pos));
    h.event(Event::PointerButton {
        pos,
        button,
        pressed: true,
        modifiers,
    });
    for _ in 0..frames {
        h.event(Event::PointerMoved(pos));
        h.step();
    }
    h.event(Event::PointerButton {
        pos,
        button,
        pressed: false,
        modifiers,
    });
    h.event(Event::ModifiersChanged(Modifiers::NONE));
    h.step();
}

#[test]
fn shift_drag_pours_and_ctrl_drag_erases() {
    let mut h = harness();
    h.step();
    let n = h.state().state.particle_count();
    let empty = world_to_screen(h.state(), Vec2::new(3.5, 1.5)).expect("canvas drawn");
    hold(&mut h, empty, PointerButton::Primary, Modifiers::SHIFT, 5);
    let poured = h.state().state.particle_count();
    assert!(poured > n, "pouring added fluid: {n} → {poured}");
    let p = h.state().state.sim.particles().expect("particles");
    let near = (0..p.len())
        .filter(|&i| (p.position[i] - Vec2::new(3.5, 1.5)).length() < 0.6)
        .count();
    assert!(near > 0, "the new fluid is under the cursor");

    let column = world_to_screen(h.state(), Vec2::new(0.5, 1.0)).expect("canvas drawn");
    hold(&mut h, column, PointerButton::Primary, Modifiers::CTRL, 3);
    let erased = h.state().state.particle_count();
    assert!(
        erased < poured,
        "erasing removed fluid: {poured} → {erased}"
    );
    assert!(h.state().state.failure.is_none(), "stays stable");
}

#[test]
fn left_drag_attracts_fluid() {
    let (before, after) = drag_test(PointerButton::Primary);
    assert!(after < before - 0.02, "mean distance {before} → {after}");
}

#[test]
fn right_drag_repels_fluid() {
    let (before, after) = drag_test(PointerButton::Secondary);
    assert!(after > before + 0.02, "mean distance {before} → {after}");
}

#[test]
fn keys_pause_step_and_reset() {
    let mut h = harness();
    h.step();
    h.key_press(egui::Key::Space);
    h.step();
    assert!(h.state().state.paused);
    let t = h.state().state.sim.time();
    h.step();
    assert_eq!(h.state().state.sim.time(), t, "paused: no stepping");
    h.key_press(egui::Key::ArrowRight);
    h.step();
    assert!(h.state().state.sim.time() > t, "single step");
    h.key_press(egui::Key::R);
    h.step();
    assert_eq!(h.state().state.sim.time(), 0.0);
}

#[test]
fn paused_frames_reuse_the_picture() {
    let mut h = harness();
    h.state_mut().state.paused = true;
    h.step();
    h.step();
    let g = h.state().state.generation;
    for _ in 0..3 {
        h.step();
    }
    assert_eq!(
        h.state().state.generation,
        g,
        "nothing changed while paused"
    );
    assert!(h.state().state.message.is_none());
}

/// A harness on `scene` with gravity as in the scene, the panel shown.
fn panel_harness(scene: Scene) -> Harness<'static, FlotApp> {
    let state = AppState::new(scene, "test").expect("valid");
    let mut app = FlotApp::new(state, Settings::default());
    app.fixed_dt = Some(1.0 / 60.0);
    app.settings.show_plots = false;
    Harness::builder()
        .with_size(egui::vec2(1200.0, 800.0))
        .with_accessibility_check(false)
        .build_ui_state(|ui, app: &mut FlotApp| app.show(ui), app)
}

fn kinetic_energy(h: &Harness<'_, FlotApp>) -> f64 {
    h.state().state.sim.diagnostics().kinetic_energy
}

#[test]
fn viscosity_slider_changes_the_flow() {
    // Two identical dam breaks; in one the viscosity is raised through its
    // slider (an accessibility SetValue, as a screen reader would).
    let mut plain = panel_harness(small_dam());
    let mut viscous = panel_harness(small_dam());
    plain.step();
    viscous.step();
    viscous
        .get_by_role_and_label(egui::Role::Slider, "viscosity ν [m²/s]")
        .set_value_accesskit(0.2);
    viscous.step();
    let SolverConfig::Sph(p) = &viscous.state().state.sim.scene().solver else {
        panic!("an SPH scene");
    };
    assert_eq!(p.viscosity, 0.2, "the slider reached the solver");
    assert!(viscous.state().state.message.is_none());
    plain.step();
    // Same simulated time for both (frames end after a varying number of
    // adaptive steps).
    for h in [&mut plain, &mut viscous] {
        h.state_mut().state.sim.advance_to(0.3).expect("stable");
    }
    let (kp, kv) = (kinetic_energy(&plain), kinetic_energy(&viscous));
    assert!(
        kv < 0.95 * kp,
        "viscosity slows the collapse: kinetic energy {kv} vs {kp} J/m"
    );
}

#[test]
fn particle_count_slider_rebuilds_the_scene() {
    let mut h = panel_harness(small_dam());
    h.step();
    h.step();
    let n = h.state().state.particle_count();
    assert!(h.state().state.sim.time() > 0.0);
    h.get_by_role_and_label(egui::Role::Slider, "particle count")
        .set_value_accesskit(2.0 * n as f64);
    h.step();
    let m = h.state().state.particle_count();
    assert!(
        (m as f64 / n as f64 - 2.0).abs() < 0.2,
        "{n} → {m} particles, asked for twice as many"
    );
    let spacing = super::state::solver_spacing(h.state().state.sim.scene()).expect("SPH");
    assert!(spacing < 0.04, "finer spacing {spacing} m");
    assert!(h.state().state.sim.time() < 0.05, "rebuilt from the start");
}

/// The default scene after a fixed number of steps, one wgpu snapshot per
/// colour mode (the toolbar's wall-clock rates masked).
#[test]
fn snapshot_per_colour_mode() {
    let scene = Scene::builtin(flot::scene::DEFAULT_SCENE).expect("built-in");
    let mut state = AppState::new(scene, flot::scene::DEFAULT_SCENE).expect("valid");
    state.paused = true;
    // One worker: the picture must not depend on the machine's core count.
    crate::cli::with_threads(Some(1), || {
        for _ in 0..2000 {
            state.step_once();
        }
    })
    .expect("thread pool");
    assert!(state.failure.is_none(), "stable");
    let mut app = FlotApp::new(state, Settings::default());
    app.fixed_dt = Some(1.0 / 60.0);
    app.settings.show_panel = false;
    app.settings.show_plots = false;
    // A few hundred pixels of slack (of 576 000) for anti-aliasing that may
    // differ between Mesa versions; moved or recoloured fluid alters far more.
    let mut h = Harness::builder()
        .with_size(egui::vec2(960.0, 600.0))
        .with_options(egui_kittest::SnapshotOptions::new().max_failed_pixels(300))
        .with_accessibility_check(false)
        .build_ui_state(|ui, app: &mut FlotApp| app.show(ui), app);
    let mut pictures = Vec::new();
    for field in crate::render::ColorField::ALL {
        h.state_mut().settings.color = field;
        h.step();
        h.step();
        let legend = h.state().legend.expect("legend drawn");
        assert_eq!(legend.scalar, field.scalar());
        // The rates are wall-clock measurements: mask them and what follows.
        let stats = h.get_by_label_contains("FPS").rect();
        let width = h.ctx.content_rect().width();
        h.mask(egui::Rect::from_min_max(
            stats.min,
            egui::pos2(width, stats.max.y),
        ));
        pictures.push(h.render().expect("wgpu renders"));
        let key = clap::ValueEnum::to_possible_value(&field).expect("every field is listed");
        h.snapshot(format!("dam_break_{}", key.get_name()));
    }
    for i in 0..pictures.len() {
        for j in i + 1..pictures.len() {
            assert_ne!(pictures[i], pictures[j], "modes {i} and {j} look the same");
        }
    }
}

#[test]
fn every_builtin_scene_opens_and_runs() {
    let mut h = panel_harness(small_dam());
    for (name, _) in Scene::builtins() {
        h.state_mut()
            .state
            .load(name)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        for _ in 0..3 {
            h.step();
        }
        let st = &h.state().state;
        assert_eq!(st.scene.name, name);
        assert!(st.failure.is_none(), "{name}: {:?}", st.failure);
        assert!(st.sim.time() > 0.0, "{name} advanced");
    }
}

/// A harness on the lid-driven cavity at `n`², plots hidden.
fn grid_harness(name: &str, n: u32) -> Harness<'static, FlotApp> {
    let mut scene = Scene::builtin(name).expect("built-in");
    scene
        .set_path("solver.resolution", &n.to_string())
        .expect("in range");
    let state = AppState::new(scene, name).expect("valid");
    let mut app = FlotApp::new(state, Settings::default());
    app.fixed_dt = Some(1.0 / 60.0);
    app.settings.show_plots = false;
    Harness::builder()
        .with_size(egui::vec2(1000.0, 700.0))
        .with_accessibility_check(false)
        .build_ui_state(|ui, app: &mut FlotApp| app.show(ui), app)
}

#[test]
fn lid_cavity_canvas_shows_each_cell_field() {
    use crate::render::grid::GridField;
    let mut h = grid_harness("lid-cavity", 32);
    for _ in 0..30 {
        h.step();
    }
    assert!(h.state().state.sim.time() > 0.1, "the cavity runs");
    h.state_mut().state.paused = true;
    let mut pictures = Vec::new();
    for field in [GridField::Speed, GridField::Pressure, GridField::Vorticity] {
        h.state_mut().settings.grid_color = field;
        h.step();
        let app = h.state();
        let legend = app.legend.expect("grid scenes have a legend");
        assert_eq!(legend.scalar, field.scalar());
        assert!(legend.min < legend.max, "{field:?}: empty range");
        let image = app.image.clone();
        let first = image.pixels[image.pixels.len() / 2];
        let other = image.pixels.iter().filter(|&&p| p != first).count();
        assert!(
            other > image.pixels.len() / 10,
            "{field:?}: the canvas is uniform"
        );
        pictures.push(image);
    }
    assert_ne!(pictures[0], pictures[1], "speed and pressure look the same");
    assert_ne!(
        pictures[1], pictures[2],
        "pressure and vorticity look the same"
    );
    assert_ne!(
        pictures[0], pictures[2],
        "speed and vorticity look the same"
    );

    h.state_mut().settings.streamlines = true;
    h.step();
    assert!(h.state().streamlines.len() > 8, "streamlines traced");
}

#[test]
fn left_drag_on_the_cylinder_moves_it() {
    drag_cylinder("wind-tunnel", 64, Vec2::new(0.4, 0.5), Vec2::new(0.8, 0.3));
}

#[test]
fn left_drag_on_the_flip_cylinder_moves_it() {
    drag_cylinder("flip-tank", 48, Vec2::new(1.4, 0.75), Vec2::new(1.0, 0.5));
}

/// Drags the obstacle at `start` of scene `name` (at `n` cells) to `to` with
/// the left button and checks that it followed.
fn drag_cylinder(name: &str, n: u32, start: Vec2, to_world: Vec2) {
    let mut h = grid_harness(name, n);
    h.step();
    let obstacle =
        |h: &Harness<'_, FlotApp>| Vec2::from(h.state().state.sim.solver().obstacles()[0].center);
    assert_eq!(obstacle(&h), start);
    let from = world_to_screen(h.state(), start).expect("canvas drawn");
    let to = world_to_screen(h.state(), to_world).expect("canvas drawn");
    let modifiers = Modifiers::NONE;
    h.event(Event::PointerMoved(from));
    h.event(Event::PointerButton {
        pos: from,
        button: PointerButton::Primary,
        pressed: true,
        modifiers,
    });
    h.step();
    for k in 1..=20 {
        h.event(Event::PointerMoved(from + (to - from) * (k as f32 / 20.0)));
        h.step();
    }
    h.event(Event::PointerButton {
        pos: to,
        button: PointerButton::Primary,
        pressed: false,
        modifiers,
    });
    h.step();
    let moved = obstacle(&h);
    assert!(
        (moved - to_world).length() < 0.05,
        "{name}: the cylinder followed the cursor to {moved}"
    );
    assert!(h.state().state.grabbed.is_none(), "released");
    assert!(h.state().state.failure.is_none(), "stays stable");
}

#[test]
fn flip_scene_shows_particles_or_its_grid_cells() {
    use crate::render::grid::GridField;
    let mut h = grid_harness("flip-tank", 32);
    for _ in 0..10 {
        h.step();
    }
    h.state_mut().state.paused = true;
    h.step();
    let particles = h.state().image.clone();
    assert!(
        h.state()
            .legend
            .is_some_and(|l| l.scalar.label == "speed |v|")
    );
    h.state_mut().settings.flip_cells = true;
    let mut pictures = vec![particles];
    for field in GridField::FLIP {
        h.state_mut().settings.flip_cell_color = field;
        h.step();
        let legend = h.state().legend.expect("a legend");
        assert_eq!(legend.scalar, field.scalar());
        assert!(legend.min < legend.max, "{field:?}: empty range");
        pictures.push(h.state().image.clone());
    }
    for i in 0..pictures.len() {
        for j in i + 1..pictures.len() {
            assert_ne!(
                pictures[i], pictures[j],
                "pictures {i} and {j} look the same"
            );
        }
    }
}

#[test]
fn alt_drag_paints_walls_and_alt_right_drag_erases_them() {
    let mut h = grid_harness("paint", 48);
    h.step();
    let at = Vec2::new(0.5, 0.85);
    let solid = |h: &Harness<'_, FlotApp>| {
        let g = h.state().state.sim.grid().expect("grid scene");
        let (i, j) = ((at.x / g.cell_size) as usize, (at.y / g.cell_size) as usize);
        g.is_solid(i, j)
    };
    assert!(!solid(&h), "open before painting");
    let pos = world_to_screen(h.state(), at).expect("canvas drawn");
    hold(&mut h, pos, PointerButton::Primary, Modifiers::ALT, 3);
    assert!(solid(&h), "Alt + drag painted a wall");
    hold(&mut h, pos, PointerButton::Secondary, Modifiers::ALT, 3);
    assert!(!solid(&h), "Alt + right drag erased it");
}

#[test]
fn validation_scenes_overlay_their_published_data() {
    use super::validation::Overlay;
    for (name, dam, cavity) in [
        ("dam-break", true, false),
        ("dam-break-flip", true, false),
        ("lid-cavity", false, true),
        ("hydrostatic", false, false),
        ("wind-tunnel", false, false),
    ] {
        let st = AppState::new(Scene::builtin(name).expect("built-in"), name).expect("valid");
        assert_eq!(
            matches!(st.overlay, Some(Overlay::DamBreak { .. })),
            dam,
            "{name}"
        );
        assert_eq!(
            matches!(st.overlay, Some(Overlay::Cavity { .. })),
            cavity,
            "{name}"
        );
    }
    // The dam break's front is recorded as it runs and moves away from the column.
    let mut st = AppState::new(small_dam(), "dam-break").expect("valid");
    while st.sim.time() < 0.1 {
        st.step_once();
    }
    let (first, last) = (st.front[0], *st.front.last().expect("samples"));
    assert!(
        (first[1] - 1.0).abs() < 0.05,
        "starts at the column: {first:?}"
    );
    assert!(last[0] > 0.4 && last[1] > 1.05, "front moved: {last:?}");
    // A cavity whose lid stands still is not Ghia's cavity.
    let mut c = Scene::builtin("lid-cavity").expect("built-in");
    c.set_path("solver.top.velocity", "0").expect("valid");
    assert!(Overlay::detect(&c).is_none());
}

/// Frames with `st` stepping on its worker until `done(st)`, at most 60 s.
fn frames_until(st: &mut AppState, what: &str, done: impl Fn(&AppState) -> bool) {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while !done(st) {
        st.advance_frame(1.0 / 60.0, super::app::STEP_BUDGET);
        std::thread::sleep(std::time::Duration::from_millis(2));
        assert!(std::time::Instant::now() < deadline, "timed out: {what}");
    }
}

/// The small dam break stepping on its worker, 0.02 s in, with a batch out.
fn running_on_worker() -> AppState {
    let mut st = AppState::new(small_dam(), "dam-break").expect("valid");
    st.step_on_worker();
    frames_until(&mut st, "first batches", |s| s.sim.time() > 0.02);
    frames_until(&mut st, "a batch out", AppState::stepping);
    st
}

#[test]
fn worker_steps_off_the_frame_and_keeps_what_the_tools_changed() {
    use super::state::{Interaction, ToolKind};
    // Pour while a batch is out: shown at once, and kept by the worker.
    let mut st = running_on_worker();
    let before = st.particle_count();
    st.interact(Some(Interaction {
        kind: ToolKind::Pour,
        position: Vec2::new(3.5, 2.0),
        radius: 0.3,
        strength: 1.0,
        velocity: Vec2::ZERO,
    }));
    let poured = st.particle_count();
    assert!(poured > before + 10, "{before} -> {poured}");
    // The batches that were out did not have the pour (the one sent next
    // has); what each of them shows has it, once.
    let g = st.generation;
    frames_until(&mut st, "the batch that was out", |s| {
        assert_eq!(s.particle_count(), poured, "every frame shows the pour");
        s.generation > g
    });
    let t = st.sim.time();
    frames_until(&mut st, "later batches", |s| {
        assert_eq!(s.particle_count(), poured, "the poured fluid stays");
        s.sim.time() > t + 0.02
    });
    // The history follows the batches in time order.
    assert!(st.history.windows(2).all(|w| w[0].time < w[1].time));
}

#[test]
fn the_diagnostics_shown_follow_every_change() {
    use super::state::{Interaction, ToolKind};
    // Taken once per state: each change must drop them, or the toolbar and
    // the stats show the state before it.
    fn shown(st: &mut AppState, before: &Diagnostics, what: &str) -> Diagnostics {
        let d = st.diagnostics();
        assert_eq!(d, st.sim.diagnostics(), "{what}: stale");
        assert_ne!(&d, before, "{what} changed nothing");
        assert_eq!(st.diagnostics(), d, "{what}: taken again, the same");
        d
    }
    let mut st = AppState::new(small_dam(), "dam-break").expect("valid");
    st.paused = true;
    let d = st.diagnostics();
    let tool = |kind, x| {
        Some(Interaction {
            kind,
            position: Vec2::new(x, 0.5),
            radius: 0.3,
            strength: 1.0,
            velocity: Vec2::ZERO,
        })
    };
    st.step_once();
    let d = shown(&mut st, &d, "a step");
    st.interact(tool(ToolKind::Pour, 3.5));
    let d = shown(&mut st, &d, "a pour");
    st.interact(tool(ToolKind::Erase, 0.5));
    let d = shown(&mut st, &d, "an erase");
    st.edit(|s| s.set_path("gravity", "[0.0, -5.0]").expect("valid"))
        .expect("accepted");
    let d = shown(&mut st, &d, "a gravity edit");
    st.paused = false;
    st.advance_frame(1.0 / 60.0, super::app::STEP_BUDGET);
    let d = shown(&mut st, &d, "a frame's steps");
    st.reset();
    shown(&mut st, &d, "a reset");
}

#[test]
fn the_worker_has_its_next_job_queued_and_answers_in_order() {
    use super::stepper::Stepper;
    let sim = flot::Simulation::new(small_dam()).expect("valid");
    let mut st = Stepper::new(&sim);
    let run = sim.scene().run;
    // Two jobs go out before either comes back, so the worker never waits
    // for the window's next frame; a third waits for a result.
    let first = st.dispatch(Vec::new(), run, 0.01);
    assert!(st.ready());
    std::thread::sleep(std::time::Duration::from_millis(10));
    let second = st.dispatch(Vec::new(), run, 0.01);
    assert!(second > first);
    assert!(!st.ready(), "two jobs out at most");
    let a = st.wait().expect("the first job's result");
    assert!(st.ready());
    let b = st.wait().expect("the second job's result");
    assert_eq!((a.seq, b.seq), (first, second));
    assert!(b.sim.time() > a.sim.time() && a.sim.time() > 0.0);
    assert!(st.wait().is_none(), "nothing out");
}

#[test]
fn worker_reset_drops_the_batch_in_flight_and_single_steps_stay_single() {
    let mut st = running_on_worker();
    let t_before = st.sim.time();
    st.reset();
    assert_eq!(st.sim.time(), 0.0);
    let g = st.generation;
    frames_until(&mut st, "a batch after the reset", |s| s.generation > g);
    assert!(
        st.sim.time() < t_before,
        "the batch of before the reset is not shown: {} vs {t_before}",
        st.sim.time()
    );
    assert!(st.history.iter().all(|s| s.time <= st.sim.time()));
    // Paused: what is shown is what the single step starts from.
    st.paused = true;
    frames_until(&mut st, "the last batch back", |s| !s.stepping());
    let steps = st.sim.solver().step_count();
    st.step_once();
    assert_eq!(st.sim.solver().step_count(), steps + 1);
    for _ in 0..5 {
        st.advance_frame(1.0 / 60.0, super::app::STEP_BUDGET);
    }
    assert_eq!(st.sim.solver().step_count(), steps + 1, "paused");
}

#[test]
fn worker_instability_pauses_with_a_message() {
    let mut st = unstable_dam();
    st.step_on_worker();
    frames_until(&mut st, "the instability", |s| s.failure.is_some());
    assert!(st.paused);
    st.reset();
    assert!(st.failure.is_none());
}

#[test]
fn left_drag_attracts_fluid_with_the_stepping_thread() {
    // The window's path: tools reach the worker as commands, batch by batch.
    let mut h = harness();
    h.state_mut().state.step_on_worker();
    h.step();
    let cursor = Vec2::new(1.2, 1.0);
    let pos = world_to_screen(h.state(), cursor).expect("canvas drawn");
    let ids = ids_near(h.state(), cursor, 0.5);
    let before = mean_distance(h.state(), &ids, cursor);
    let t0 = h.state().state.sim.time();
    h.event(Event::PointerMoved(pos));
    h.event(Event::PointerButton {
        pos,
        button: PointerButton::Primary,
        pressed: true,
        modifiers: Modifiers::NONE,
    });
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    // As long as the 15 frames of `left_drag_attracts_fluid` (0.25 s).
    while h.state().state.sim.time() < t0 + 0.25 {
        h.event(Event::PointerMoved(pos));
        h.step();
        std::thread::sleep(std::time::Duration::from_millis(5));
        assert!(std::time::Instant::now() < deadline, "timed out");
    }
    let after = mean_distance(h.state(), &ids, cursor);
    assert!(h.state().state.failure.is_none(), "stays stable");
    assert!(after < 0.9 * before, "pulled in: {before} → {after}");
}

/// A canvas larger than the GPU's largest texture (a tall window, or HiDPI) is
/// rasterised at a lower resolution and stretched, not refused: egui panics on
/// a texture side above `max_texture_side` (2048 here).
#[test]
fn a_canvas_taller_than_the_largest_texture_is_drawn() {
    let mut app = FlotApp::new(
        AppState::new(small_dam(), "test").expect("valid"),
        Settings::default(),
    );
    app.fixed_dt = Some(1.0 / 60.0);
    app.settings.show_plots = false;
    let mut h = Harness::builder()
        .with_size(egui::vec2(900.0, 2400.0))
        .with_accessibility_check(false)
        .build_ui_state(|ui, app: &mut FlotApp| app.show(ui), app);
    h.step();
    h.step();
    let max_side = h.ctx.input(|i| i.max_texture_side);
    let canvas = h.state().canvas_rect.expect("canvas laid out");
    assert!(canvas.height() > max_side as f32, "canvas {canvas:?}");
    let size = h.state().texture.as_ref().expect("texture").size();
    assert!(
        size[0] <= max_side && size[1] <= max_side,
        "texture {size:?}"
    );
    assert!(
        size[1] * 10 >= max_side * 9,
        "texture {size:?} uses the room it has"
    );
}

/// The "slower than asked" line tells a WCSPH user that DFSPH takes 10–20×
/// longer steps: so it does on the default scene (5k particles) over its
/// first 0.2 s (×20.0 there).
#[test]
fn dfsph_steps_are_ten_to_twenty_times_longer_on_the_default_scene() {
    let mean_dt = |method: &str| {
        let mut s = Scene::builtin(flot::scene::DEFAULT_SCENE).expect("built-in");
        s.set_path("solver.method", method).expect("valid");
        let mut sim = flot::Simulation::new(s).expect("builds");
        sim.advance_to(0.2).expect("stable");
        sim.time() / sim.diagnostics().step as f64
    };
    let (wcsph, dfsph) = (mean_dt("\"wcsph\""), mean_dt("\"dfsph\""));
    let ratio = dfsph / wcsph;
    eprintln!(
        "default scene, mean dt over 0.2 s: WCSPH {wcsph:.3e} s, DFSPH {dfsph:.3e} s, ×{ratio:.1}"
    );
    assert!((8.0..30.0).contains(&ratio), "DFSPH's steps ×{ratio}");
    let SolverConfig::Sph(p) = Scene::builtin(flot::scene::DEFAULT_SCENE)
        .expect("built-in")
        .solver
    else {
        panic!("the default scene is SPH");
    };
    assert!(!super::canvas::slow_hint(&SolverConfig::Sph(p)).is_empty());
}

/// The plots' log scale: values ≤ 0 and non-finite ones are left out, the
/// rest plotted as log10; the axis marks each decade, and 2× and 5× within
/// it while fewer than four decades show, all inside the visible range, with
/// the larger step sizes on every second, fifth and tenth decade that keep
/// some labels when the decades are close.
#[test]
fn log_plots_leave_out_what_has_no_logarithm_and_mark_decades() {
    use super::plots::{decade_marks, log_points, log_tick};
    let points = log_points(&[
        [0.0, 0.0],
        [0.1, 2e9],
        [0.2, -1.0],
        [0.3, f64::NAN],
        [0.4, 1e3],
    ]);
    assert_eq!(points.len(), 2, "{points:?}");
    assert!((points[0][1] - 2e9f64.log10()).abs() < 1e-12 && (points[1][1] - 3.0).abs() < 1e-12);
    let marks = |lo, hi| {
        decade_marks(egui_plot::GridInput {
            bounds: (lo, hi),
            base_step_size: 0.01,
        })
    };
    let few = marks(-1.3, 1.5);
    let decades: Vec<f64> = few
        .iter()
        .filter(|m| m.step_size >= 1.0)
        .map(|m| m.value)
        .collect();
    assert_eq!(decades, [-1.0, 0.0, 1.0]);
    // 0.2, 0.5, 2, 5, 20: 1.301 is in, 1.699 and -1.301 are not.
    assert_eq!(few.len(), 8, "{few:?}");
    assert!(few.iter().all(|m| (-1.3..=1.5).contains(&m.value)));
    let many = marks(-3.0, 9.0);
    assert_eq!(many.len(), 13, "decades only over twelve decades");
    // Their step sizes let egui_plot label every fifth decade where single
    // decades are too close for a label.
    let step = |v: f64| many.iter().find(|m| m.value == v).map(|m| m.step_size);
    assert_eq!(
        (step(0.0), step(5.0), step(4.0), step(3.0)),
        (Some(100.0), Some(5.0), Some(2.0), Some(1.0))
    );
    let ticks: Vec<String> = [-3.0, -2.0, 2f64.log10() - 1.0, 3.0, 4.0, 5f64.log10() + 8.0]
        .into_iter()
        .map(log_tick)
        .collect();
    assert_eq!(ticks, ["1e-3", "0.01", "0.2", "1000", "1e4", "5e8"]);
    // The window draws them: the seed's random scene, whose start reaches
    // 2e9 J/m, with the plots on a log axis.
    let mut s = Scene::builtin("random").expect("built-in");
    s.set_path("solver.method", "\"dfsph\"").expect("valid");
    let state = AppState::new(s, "random").expect("valid");
    let mut app = FlotApp::new(state, Settings::default());
    app.fixed_dt = Some(1.0 / 60.0);
    app.settings.log_plots = true;
    let mut h = Harness::builder()
        .with_size(egui::vec2(1200.0, 800.0))
        .with_accessibility_check(false)
        .build_ui_state(|ui, app: &mut FlotApp| app.show(ui), app);
    for _ in 0..10 {
        h.step();
    }
    assert!(h.state().state.history.len() > 5, "the plots have data");
    assert!(h.state().state.failure.is_none());
}
