//! Command-line interface: argument definitions and dispatch.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use flot::Scene;
use std::path::PathBuf;

/// flot — a fast, validated 2D fluid simulator. Without a subcommand, opens the window.
#[derive(Debug, Parser)]
#[command(name = "flot", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// List the built-in scenes.
    Scenes,
    /// Print a scene as complete TOML, every default filled.
    Scene {
        /// Built-in scene name or path to a TOML file.
        scene: String,
        /// Override a field by dotted path, e.g. `solver.viscosity=0.02`.
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
    },
    /// Open the window on a scene (built-in name or TOML file).
    #[command(allow_negative_numbers = true)]
    Open {
        /// Built-in scene name or path to a TOML file.
        scene: String,
        /// Override a field by dotted path, e.g. `--set solver.spacing=0.01`.
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
        /// Start paused.
        #[arg(long)]
        paused: bool,
        /// Solver threads (default: all cores); the window draws on a thread
        /// of its own, so fewer than the cores leaves it one.
        #[arg(long)]
        threads: Option<usize>,
        /// Draw at most FPS frames per second (5 ..= 240; kept as the Display
        /// panel's frame cap). Without a GPU, drawing takes CPU from the solver.
        #[arg(long, value_name = "FPS")]
        frame_cap: Option<u32>,
    },
    /// Run a scene headless and write CSV output.
    Run(RunArgs),
    /// Measure solver throughput.
    Bench(crate::bench::BenchArgs),
    /// Run a scene headless and write PNG frames (and an animated GIF).
    Render(crate::render::export::RenderArgs),
    /// Compare the solvers with published experiments and analytic solutions.
    Validate(crate::validate::ValidateArgs),
}

/// Arguments of `flot run`.
#[derive(Debug, clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct RunArgs {
    /// Built-in scene name or path to a TOML file.
    pub scene: String,
    /// Override a field by dotted path, e.g. `--set solver.viscosity=0.02`.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub set: Vec<String>,
    /// Simulated time to reach (s).
    #[arg(long, conflicts_with = "steps", required_unless_present = "steps")]
    pub until: Option<f64>,
    /// Number of solver steps to take.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Output directory.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Interval between output frames (s); default: 1/50 of --until.
    #[arg(long)]
    pub every: Option<f64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Frame files, comma-separated: `csv`, `vtk` (ParaView / VisIt: `.vtp`
    /// particles, `.vti` grid cells, with `.pvd` collections giving the times).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "csv")]
    pub format: Vec<Format>,
}

/// Frame file formats of `flot run`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// `particles/NNNNNN.csv`, `grid/NNNNNN.csv`.
    Csv,
    /// `particles/NNNNNN.vtp`, `grid/NNNNNN.vti`, `particles.pvd`, `grid.pvd`.
    Vtk,
}

/// Loads a built-in scene by name, or a TOML file by path, then applies `--set`s.
pub fn load_scene(spec: &str, sets: &[String]) -> Result<Scene> {
    let mut scene = if spec.ends_with(".toml") || std::path::Path::new(spec).is_file() {
        let text = std::fs::read_to_string(spec)
            .with_context(|| format!("cannot read scene file `{spec}`"))?;
        Scene::from_toml(&text).with_context(|| format!("in scene file `{spec}`"))?
    } else {
        Scene::builtin(spec)?
    };
    apply_sets(&mut scene, sets)?;
    Ok(scene)
}

/// Applies `--set PATH=VALUE` overrides to a scene.
pub fn apply_sets(scene: &mut Scene, sets: &[String]) -> Result<()> {
    for s in sets {
        let (path, value) = s.split_once('=').with_context(|| {
            format!("--set `{s}`: expected PATH=VALUE, e.g. solver.viscosity=0.02")
        })?;
        scene
            .set_path(path.trim(), value.trim())
            .with_context(|| format!("--set {s}"))?;
    }
    Ok(())
}

/// Checks `--until` (simulated seconds), for `flot run` and `flot render` alike.
pub fn check_until(t: f64) -> Result<()> {
    if !(t.is_finite() && t > 0.0 && t <= 1e6) {
        bail!(
            "--until {}: allowed 0 < SECONDS <= 1e6",
            flot::params::format_number(t, 7)
        );
    }
    Ok(())
}

/// Runs `f` on a rayon pool of `threads` workers (default: all cores).
pub fn with_threads<R: Send>(threads: Option<usize>, f: impl FnOnce() -> R + Send) -> Result<R> {
    let pool = pool_builder(threads)?
        .build()
        .context("cannot start the thread pool")?;
    Ok(pool.install(f))
}

/// A pool of `threads` workers (all cores when `None`), checked: 1 ..= 1024.
fn pool_builder(threads: Option<usize>) -> Result<rayon::ThreadPoolBuilder> {
    let b = rayon::ThreadPoolBuilder::new();
    match threads {
        None => Ok(b),
        Some(n @ 1..=1024) => Ok(b.num_threads(n)),
        Some(n) => bail!("--threads {n}: allowed 1 ..= 1024"),
    }
}

/// Executes the parsed command line.
pub fn dispatch(cli: Cli) -> Result<()> {
    match cli.command {
        None => crate::gui::run_app(None, crate::gui::Launch::default()),
        Some(Command::Open {
            scene,
            set,
            paused,
            threads,
            frame_cap,
        }) => {
            let range = crate::gui::app::FRAME_CAP;
            if let Some(fps) = frame_cap.filter(|f| !range.contains(f)) {
                bail!(
                    "--frame-cap {fps}: allowed {} ..= {} frames per second",
                    range.start(),
                    range.end()
                );
            }
            let scene = (load_scene(&scene, &set)?, scene);
            // The window's stepping thread uses the global pool.
            if threads.is_some() {
                pool_builder(threads)?
                    .build_global()
                    .context("cannot start the thread pool")?;
            }
            crate::gui::run_app(Some(scene), crate::gui::Launch { paused, frame_cap })
        }
        Some(Command::Scenes) => {
            for (name, desc) in Scene::builtins() {
                println!("{name:<14} {desc}");
            }
            Ok(())
        }
        Some(Command::Scene { scene, set }) => {
            print!("{}", load_scene(&scene, &set)?.to_toml());
            Ok(())
        }
        Some(Command::Run(args)) => crate::output::run(args),
        Some(Command::Bench(args)) => crate::bench::run(args),
        Some(Command::Render(args)) => crate::render::export::run(args),
        Some(Command::Validate(args)) => crate::validate::run(args),
    }
}
