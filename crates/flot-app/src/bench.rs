//! `flot bench`: solver throughput on the reference scenes.

use crate::cli::{apply_sets, with_threads};
use anyhow::{Context, Result, bail};
use flot::scene::SolverConfig;
use flot::sph::{DensityMethod, SphMethod};
use flot::{Scene, Simulation};
use serde::Serialize;
use web_time::Instant;

/// Arguments of `flot bench`.
#[derive(Debug, clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct BenchArgs {
    /// Solver family to measure.
    #[arg(value_enum, default_value = "sph")]
    pub solver: BenchSolver,
    /// Number of fluid particles (SPH: the dam-break column is resampled to this
    /// count; FLIP: the `flip-tank` grid is sized for four particles per fluid cell).
    #[arg(long, default_value_t = 100_000)]
    pub particles: usize,
    /// Grid: cells across the lid-driven cavity (n × n cells).
    #[arg(long, default_value_t = 256)]
    pub n: u32,
    /// Grid: Reynolds number of the cavity (sets the viscosity U·L/Re).
    #[arg(long, default_value_t = 1000.0)]
    pub re: f32,
    /// Untimed steps before timing (grid: lets the cavity flow develop), 0 ..= 10⁷.
    #[arg(long, default_value_t = 10)]
    pub warmup: u32,
    /// Override a scene field by dotted path, e.g. `--set solver.advection=semi-lagrangian`.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub set: Vec<String>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Timed steps (after the warm-up steps), 1 ..= 10⁷.
    #[arg(long, default_value_t = 100)]
    pub steps: u64,
    /// SPH and FLIP: measure this many times, each from the scene's start (the
    /// same steps, bit for bit), and report the run of median throughput with
    /// every run's figure: on a shared machine one run can be slowed by its
    /// neighbours' load (1 ..= 100).
    #[arg(long, default_value_t = 1)]
    pub repeat: u32,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Solver families `flot bench` knows.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum BenchSolver {
    /// Weakly compressible SPH on the dam break.
    Sph,
    /// Eulerian MAC grid on the lid-driven cavity.
    Grid,
    /// PIC/FLIP on the `flip-tank` scene.
    Flip,
}

#[derive(Debug, Serialize)]
struct Report {
    solver: String,
    /// The SPH method and density (empty for other solvers).
    method: String,
    scene: String,
    threads: usize,
    particles: usize,
    neighbours_per_particle: f64,
    steps: u64,
    wall_seconds: f64,
    steps_per_second: f64,
    particle_steps_per_second: f64,
    pair_interactions_per_second: f64,
    simulated_seconds_per_wall_second: f64,
    mean_dt: f64,
    /// Grid cells (FLIP; 0 otherwise).
    cells: usize,
    /// Mean pressure iterations per timed step (FLIP; 0 otherwise).
    mean_pressure_iterations: f64,
    /// Builds of the neighbour list during the timed steps (WCSPH; absent
    /// for solvers that rebuild their neighbours every step).
    neighbour_list_builds: Option<u64>,
    phases: Vec<(String, f64)>,
    /// Peak resident set of the process (MiB, Linux, the binary included):
    /// with `--repeat`, over all the runs.
    peak_rss_mib: Option<f64>,
    /// Resident memory gained over the timed steps (KiB, Linux).
    rss_growth_kib: Option<f64>,
    /// CPU time of the process over the timed loop (Linux): on a loaded machine
    /// wall time overstates the cost, CPU time does not.
    cpu_seconds: Option<f64>,
    /// Throughput of each of the `--repeat` runs (particle-steps/s), in run
    /// order; the rest of the report is the median run's.
    repeats: Vec<f64>,
}

/// User + system CPU time of this process so far (Linux, /proc/self/stat fields
/// 14–15 in USER_HZ = 100 ticks per second, fixed by the kernel's ABI).
pub(crate) fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name (field 2) may contain spaces: count fields after its ')'.
    let rest = stat.rsplit_once(')')?.1;
    let mut f = rest.split_whitespace().skip(11);
    let utime: f64 = f.next()?.parse().ok()?;
    let stime: f64 = f.next()?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

/// A memory figure of this process from /proc/self/status (Linux), KiB:
/// `VmHWM` the peak resident set, `VmRSS` the current one.
fn status_kib(field: &str) -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Peak resident memory of this process (Linux), MiB.
fn peak_rss_mib() -> Option<f64> {
    Some(status_kib("VmHWM:")? / 1024.0)
}

/// Resident memory now (Linux), KiB.
fn rss_kib() -> Option<f64> {
    status_kib("VmRSS:")
}

/// Resident memory gained since `before` (KiB): after the warm-up every
/// buffer is sized, so a long run should add nothing.
fn growth_kib(before: Option<f64>) -> Option<f64> {
    Some(rss_kib()? - before?)
}

/// The report line of [`growth_kib`].
fn print_growth(growth: Option<f64>) {
    if let Some(g) = growth {
        println!("memory growth   {g:+.0} KiB resident over the timed steps");
    }
}

/// The dam break resampled to about `n` particles.
pub fn dam_break(n: usize) -> Result<Scene> {
    if !(100..=flot::scene::MAX_PARTICLES).contains(&n) {
        bail!(
            "--particles {n}: allowed 100 ..= {}",
            flot::scene::MAX_PARTICLES
        );
    }
    let mut scene = Scene::builtin("dam-break")?;
    let area = (scene.blocks[0].width * scene.blocks[0].height) as f64;
    let spacing = (area / n as f64).sqrt();
    scene.set_path("solver.spacing", &format!("{spacing}"))?;
    Ok(scene)
}

/// Most timed (and warm-up) steps of one bench: about two days of the 100k
/// SPH bench on this project's machine; beyond it a typo, not a measurement.
const MAX_STEPS: u64 = 10_000_000;

/// Runs the benchmark and prints its report.
pub fn run(args: BenchArgs) -> Result<()> {
    if !(1..=MAX_STEPS).contains(&args.steps) {
        bail!("--steps {}: allowed 1 ..= {MAX_STEPS}", args.steps);
    }
    if u64::from(args.warmup) > MAX_STEPS {
        bail!("--warmup {}: allowed 0 ..= {MAX_STEPS}", args.warmup);
    }
    if !(1..=100).contains(&args.repeat) {
        bail!("--repeat {}: allowed 1 ..= 100", args.repeat);
    }
    let scene = match args.solver {
        BenchSolver::Sph => {
            let mut scene = dam_break(args.particles)?;
            apply_sets(&mut scene, &args.set)?;
            scene
        }
        BenchSolver::Grid if args.repeat != 1 => {
            bail!(
                "--repeat {}: the grid bench runs once (SPH and FLIP repeat)",
                args.repeat
            )
        }
        BenchSolver::Grid => return run_grid(&args),
        BenchSolver::Flip => {
            if !(100..=flot::scene::MAX_PARTICLES).contains(&args.particles) {
                bail!(
                    "--particles {}: allowed 100 ..= {}",
                    args.particles,
                    flot::scene::MAX_PARTICLES
                );
            }
            let mut scene = flot::flip::bench_scene(args.particles)?;
            apply_sets(&mut scene, &args.set)?;
            scene
        }
    };
    let mut report = with_threads(args.threads, || -> Result<Report> {
        let mut runs = (0..args.repeat)
            .map(|_| measure(&args, scene.clone()))
            .collect::<Result<Vec<Report>>>()?;
        let repeats: Vec<f64> = runs.iter().map(|r| r.particle_steps_per_second).collect();
        runs.sort_by(|a, b| {
            a.particle_steps_per_second
                .total_cmp(&b.particle_steps_per_second)
        });
        let mut median = runs.swap_remove(runs.len() / 2);
        median.repeats = repeats;
        Ok(median)
    })??;
    report.peak_rss_mib = peak_rss_mib();
    print_report(&args, &report)
}

/// One measurement: the scene from its start, the warm-up, then the timed steps.
fn measure(args: &BenchArgs, scene: Scene) -> Result<Report> {
    let mut sim = Simulation::new(scene)?;
    for _ in 0..args.warmup {
        sim.step()?;
    }
    sim.solver_mut().counters_mut().reset();
    let t0 = sim.time();
    let (mut pairs, mut iterations, mut wall) = (0u64, 0u64, 0.0f64);
    let rss0 = rss_kib();
    let cpu0 = process_cpu_seconds();
    let builds0 = sim.solver().neighbour_list_builds();
    for _ in 0..args.steps {
        // Only the steps are timed; between them only cheap counters are read
        // (a full diagnostics read walks every particle and cools the caches).
        let start = Instant::now();
        sim.step()?;
        wall += start.elapsed().as_secs_f64();
        pairs += sim.solver().pairs_last_step();
        iterations += sim.solver().iterations_last_step();
    }
    // CPU time spans the loop, the counter reads included.
    let cpu = cpu0.and_then(|a| Some(process_cpu_seconds()? - a));
    let rss_growth_kib = growth_kib(rss0);
    let d = sim.diagnostics();
    let c = sim.solver().counters();
    let steps = args.steps as f64;
    Ok(Report {
        solver: sim.solver().kind().to_string(),
        method: sph_method(&sim.scene().solver),
        scene: sim.scene().name.clone(),
        threads: rayon::current_num_threads(),
        particles: d.particles,
        neighbours_per_particle: d.neighbours_per_particle,
        steps: args.steps,
        wall_seconds: wall,
        steps_per_second: steps / wall,
        particle_steps_per_second: d.particles as f64 * steps / wall,
        pair_interactions_per_second: pairs as f64 / wall,
        simulated_seconds_per_wall_second: (sim.time() - t0) / wall,
        mean_dt: (sim.time() - t0) / steps,
        cells: sim.grid().map_or(0, |g| g.nx * g.ny),
        mean_pressure_iterations: iterations as f64 / steps,
        neighbour_list_builds: builds0
            .zip(sim.solver().neighbour_list_builds())
            .map(|(a, b)| b - a),
        phases: c
            .names()
            .iter()
            .zip(c.total())
            .map(|(n, t)| (n.to_string(), t / steps))
            .collect(),
        peak_rss_mib: None,
        rss_growth_kib,
        cpu_seconds: cpu,
        repeats: Vec::new(),
    })
}

/// "WCSPH, summation density", "DFSPH", or empty for solvers without a choice.
fn sph_method(solver: &SolverConfig) -> String {
    let SolverConfig::Sph(p) = solver else {
        return String::new();
    };
    match (p.method, p.density_method) {
        (SphMethod::Dfsph, _) => "DFSPH".into(),
        (SphMethod::Wcsph, DensityMethod::Summation) => "WCSPH, summation density".into(),
        (SphMethod::Wcsph, DensityMethod::Continuity) => "WCSPH, continuity density".into(),
    }
}

/// Prints `report` as a table, or as JSON with `--json`.
fn print_report(args: &BenchArgs, report: &Report) -> Result<()> {
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("solver          {} ({})", report.solver, report.scene);
        if !report.method.is_empty() {
            println!("method          {}", report.method);
        }
        println!("threads         {}", report.threads);
        println!("particles       {}", report.particles);
        println!(
            "neighbours      {:.1} per particle",
            report.neighbours_per_particle
        );
        println!(
            "steps           {} in {:.3} s ({:.1} steps/s)",
            report.steps, report.wall_seconds, report.steps_per_second
        );
        if report.cells > 0 {
            println!(
                "grid            {} cells, {:.1} pressure iterations per step",
                report.cells, report.mean_pressure_iterations
            );
        } else if report.mean_pressure_iterations > 0.0 {
            println!(
                "pressure solves {:.1} iterations per step (both DFSPH solves)",
                report.mean_pressure_iterations
            );
        }
        if let Some(builds) = report.neighbour_list_builds {
            println!(
                "neighbour list  rebuilt {} times in {} steps",
                builds, report.steps
            );
        }
        println!(
            "throughput      {:.2} M particle-steps/s",
            report.particle_steps_per_second / 1e6
        );
        if report.repeats.len() > 1 {
            let runs: Vec<String> = report
                .repeats
                .iter()
                .map(|r| format!("{:.2}", r / 1e6))
                .collect();
            println!(
                "repeats         median of {} runs: {} M (the rest of the report is the median run's)",
                runs.len(),
                runs.join(", ")
            );
        }
        if let Some(cpu) = report.cpu_seconds.filter(|&c| c > 0.0) {
            let work = if report.particles > 0 {
                (report.particles, "particle")
            } else {
                (report.cells, "cell")
            };
            println!(
                "cpu time        {:.3} s: {:.2} M {}-steps per CPU-second",
                cpu,
                work.0 as f64 * report.steps as f64 / cpu / 1e6,
                work.1
            );
        }
        println!(
            "pairs           {:.1} M pair interactions/s",
            report.pair_interactions_per_second / 1e6
        );
        println!(
            "simulated       {:.4} s per wall second (mean dt {:.3e} s)",
            report.simulated_seconds_per_wall_second, report.mean_dt
        );
        if let Some(m) = report.peak_rss_mib {
            // The process's high-water mark: with repeats it also holds what
            // glibc's malloc kept on its heap of the earlier runs' buffers
            // (README, Performance).
            let over = match report.repeats.len() {
                0 | 1 => String::new(),
                n => format!(", the process's peak over the {n} runs"),
            };
            println!(
                "peak memory     {:.1} MiB ({:.0} B per particle incl. binary{over})",
                m,
                m * 1048576.0 / report.particles as f64
            );
        }
        print_growth(report.rss_growth_kib);
        println!("time per step, by phase:");
        for (name, t) in &report.phases {
            println!("  {name:<18} {:8.3} ms", t * 1e3);
        }
    }
    Ok(())
}

#[derive(Debug, Serialize)]
struct GridReport {
    solver: String,
    scene: String,
    threads: usize,
    nx: usize,
    ny: usize,
    reynolds: f32,
    projection: String,
    steps: u32,
    wall_seconds: f64,
    steps_per_second: f64,
    cell_steps_per_second: f64,
    mean_pressure_iterations: f64,
    max_pressure_iterations: u32,
    max_relative_divergence: f64,
    final_max_divergence: f64,
    phases: Vec<(String, f64)>,
    /// Peak resident set of the process (MiB, Linux, the binary included).
    peak_rss_mib: Option<f64>,
    /// Resident memory gained over the timed steps (KiB, Linux).
    rss_growth_kib: Option<f64>,
}

/// `flot bench grid`: the lid-driven cavity at n × n cells and Reynolds number `re`.
fn run_grid(args: &BenchArgs) -> Result<()> {
    let n = args.n;
    let steps = u32::try_from(args.steps)
        .ok()
        .filter(|&s| s <= 1_000_000)
        .with_context(|| format!("--steps {}: allowed 1 ..= 1000000", args.steps))?;
    let mut scene =
        flot::grid::lid_cavity(n, args.re).with_context(|| format!("--n {n} --re {}", args.re))?;
    apply_sets(&mut scene, &args.set)?;
    let report = with_threads(args.threads, || -> Result<GridReport> {
        let mut sim = Simulation::new(scene)?;
        // The warm-up here, not in `grid::bench`, so that the memory figure
        // covers the timed steps only.
        for _ in 0..args.warmup {
            sim.step()?;
        }
        let rss0 = rss_kib();
        let b = flot::grid::bench(&mut sim, 0, steps)?;
        let rss_growth_kib = growth_kib(rss0);
        let projection = match sim.solver_mut().grid_mut() {
            Some(g) => format!("{:?}", g.params().projection),
            None => String::new(),
        };
        Ok(GridReport {
            solver: sim.solver().kind().to_string(),
            scene: sim.scene().name.clone(),
            threads: rayon::current_num_threads(),
            nx: b.nx,
            ny: b.ny,
            reynolds: args.re,
            projection,
            steps: b.steps,
            wall_seconds: b.seconds,
            steps_per_second: b.steps_per_second,
            cell_steps_per_second: b.cell_steps_per_second,
            mean_pressure_iterations: b.mean_iterations,
            max_pressure_iterations: b.max_iterations,
            max_relative_divergence: b.max_relative_divergence,
            final_max_divergence: sim.diagnostics().max_divergence,
            phases: b
                .phases
                .iter()
                .map(|(name, t)| (name.to_string(), t / steps as f64))
                .collect(),
            peak_rss_mib: peak_rss_mib(),
            rss_growth_kib,
        })
    })??;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    let r = &report;
    println!(
        "solver          {} ({}, Re {})",
        r.solver, r.scene, r.reynolds
    );
    println!("threads         {}", r.threads);
    println!("cells           {} x {}", r.nx, r.ny);
    println!("steps           {} in {:.3} s", r.steps, r.wall_seconds);
    println!("throughput      {:.1} steps/s", r.steps_per_second);
    println!(
        "                {:.2} M cell-steps/s",
        r.cell_steps_per_second / 1e6
    );
    println!(
        "pressure        {}: {:.1} iterations per step (max {})",
        r.projection, r.mean_pressure_iterations, r.max_pressure_iterations
    );
    println!(
        "divergence      max |div u|·h/U {:.2e} over the timed steps; last step {:.3e} 1/s",
        r.max_relative_divergence, r.final_max_divergence
    );
    if let Some(m) = r.peak_rss_mib {
        println!("peak memory     {m:.1} MiB");
    }
    print_growth(r.rss_growth_kib);
    println!("time per step, by phase:");
    for (name, t) in &r.phases {
        println!("  {name:<18} {:8.3} ms", t * 1e3);
    }
    Ok(())
}
