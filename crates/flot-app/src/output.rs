//! `flot run`: headless runs writing the scene, statistics and particle or
//! grid files (CSV, and VTK through [`crate::vtk`]).

use crate::bench::process_cpu_seconds;
use crate::cli::{Format, RunArgs, check_until, load_scene, with_threads};
use crate::vtk;
use anyhow::{Context, Result, bail};
use flot::Simulation;
use flot::params::format_number;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::{Duration, Instant};

/// Runs the scene and writes `scene.toml`, `stats.csv`, `frames.csv` and, per
/// frame, `particles/NNNNNN.csv` (particle solvers) and/or `grid/NNNNNN.csv`
/// (grid solvers; FLIP writes both, and `frames.csv` names the particle file);
/// with `--format vtk`, `.vtp` / `.vti` files instead or as well, and the
/// `particles.pvd` / `grid.pvd` collections; at the end `run.json`, where the
/// run's wall clock went ([`Timing`]), also printed as one line.
pub fn run(args: RunArgs) -> Result<()> {
    let started = Instant::now();
    let scene = load_scene(&args.scene, &args.set)?;
    if let Some(t) = args.until {
        check_until(t)?;
    }
    if let Some(0) = args.steps {
        bail!("--steps must be at least 1");
    }
    let every = match (args.every, args.until) {
        (Some(e), _) if !(e.is_finite() && e > 0.0) => {
            bail!(
                "--every {}: must be a positive number of seconds",
                format_number(e, 7)
            )
        }
        (Some(e), Some(t)) if t / e > 1e6 => {
            bail!(
                "--every {}: would write more than a million frames",
                format_number(e, 7)
            )
        }
        (Some(e), _) => Some(e),
        (None, Some(t)) => Some(t / 50.0),
        (None, None) => None,
    };
    let out = &args.out;
    let toml = scene.to_toml();
    let mut sim = Simulation::new(scene)?;
    let has_particles = sim.particles().is_some();
    let has_grid = sim.grid().is_some();
    let frame_dir = if has_particles { "particles" } else { "grid" };
    let csv = args.format.contains(&Format::Csv);
    let vtk = args.format.contains(&Format::Vtk);
    // frames.csv names the CSV file when there is one.
    let frame_ext = match (csv, has_particles) {
        (true, _) => "csv",
        (false, true) => "vtp",
        (false, false) => "vti",
    };
    let mut vtp = vtk::Collection::new(out.join("particles.pvd"));
    let mut vti = vtk::Collection::new(out.join("grid.pvd"));
    for (dir, used) in [("particles", has_particles), ("grid", has_grid)] {
        if used {
            fs::create_dir_all(out.join(dir))
                .with_context(|| format!("cannot create `{}`", out.display()))?;
        }
    }
    fs::write(out.join("scene.toml"), toml).context("cannot write scene.toml")?;
    let mut stats =
        BufWriter::new(File::create(out.join("stats.csv")).context("cannot create stats.csv")?);
    let mut frames =
        BufWriter::new(File::create(out.join("frames.csv")).context("cannot create frames.csv")?);
    writeln!(
        stats,
        "t,step,dt,particles,kinetic_energy,potential_energy,max_density_error,mean_density_error,neighbours_per_particle,max_speed,max_divergence,pressure_iterations"
    )?;
    writeln!(frames, "frame,t,file")?;
    let total = args
        .until
        .map(|t| (t * 1000.0) as u64)
        .or(args.steps)
        .unwrap_or(1);
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {percent:>3}% {msg} eta {eta}")
            .expect("static progress template"),
    );
    let until = args.until;
    let steps = args.steps;
    // Wall clock of the steps alone and of the frames' files, apart: a peer's
    // figure times its stepping loop (benches/peers), and the rest is not the
    // solver's.
    let mut stepping = Clock::default();
    let mut writing = Duration::ZERO;
    let mut setup = Duration::ZERO;
    let mut threads = 0;
    let result = with_threads(args.threads, || -> Result<()> {
        threads = rayon::current_num_threads();
        let mut frame = 0u64;
        let mut write_frame = |sim: &Simulation, frame: &mut u64| -> Result<()> {
            let t0 = Instant::now();
            let file = |dir: &str, ext: &str| format!("{dir}/{:06}.{ext}", *frame);
            let name = file(frame_dir, frame_ext);
            if has_particles && csv {
                write_particles(sim, &out.join(file("particles", "csv")))?;
            }
            if has_grid && csv {
                write_grid(sim, &out.join(file("grid", "csv")))?;
            }
            if has_particles && vtk {
                vtk::write_particles(sim, &out.join(file("particles", "vtp")))?;
                vtp.push(sim.time(), file("particles", "vtp"));
            }
            if has_grid && vtk {
                vtk::write_grid(sim, &out.join(file("grid", "vti")))?;
                vti.push(sim.time(), file("grid", "vti"));
            }
            writeln!(frames, "{},{},{}", *frame, sim.time(), name)?;
            let d = sim.diagnostics();
            writeln!(
                stats,
                "{},{},{},{},{},{},{},{},{},{},{},{}",
                d.time,
                d.step,
                d.dt,
                d.particles,
                d.kinetic_energy,
                d.potential_energy,
                d.max_density_error,
                d.mean_density_error,
                d.neighbours_per_particle,
                d.max_speed,
                d.max_divergence,
                d.pressure_iterations
            )?;
            *frame += 1;
            writing += t0.elapsed();
            Ok(())
        };
        setup = started.elapsed();
        write_frame(&sim, &mut frame)?;
        match (until, steps) {
            (Some(t_end), _) => {
                let every = every.expect("set with --until");
                let mut k = 1u64;
                loop {
                    let t = (k as f64 * every).min(t_end);
                    stepping.start();
                    sim.advance_to(t)?;
                    stepping.stop();
                    write_frame(&sim, &mut frame)?;
                    bar.set_position((t * 1000.0) as u64);
                    bar.set_message(format!("t = {t:.3} s"));
                    if t >= t_end {
                        break;
                    }
                    k += 1;
                }
            }
            (None, Some(n)) => {
                let mut next = every.unwrap_or(f64::INFINITY);
                // Timed between frames, not per step: a small scene's step is
                // as short as reading the CPU time.
                stepping.start();
                for i in 0..n {
                    sim.step()?;
                    if sim.time() >= next {
                        stepping.stop();
                        write_frame(&sim, &mut frame)?;
                        stepping.start();
                        next += every.unwrap_or(f64::INFINITY);
                    }
                    bar.set_position(i + 1);
                }
                stepping.stop();
                write_frame(&sim, &mut frame)?;
            }
            (None, None) => bail!("give --until SECONDS or --steps N"),
        }
        Ok(())
    });
    bar.finish_and_clear();
    stats.flush()?;
    frames.flush()?;
    // The collections list the frames written, also when the run failed.
    if vtk && has_particles {
        vtp.write()?;
    }
    if vtk && has_grid {
        vti.write()?;
    }
    result??;
    let timing = Timing {
        simulated_seconds: sim.time(),
        steps: sim.diagnostics().step,
        threads,
        total_wall_seconds: started.elapsed().as_secs_f64(),
        setup_wall_seconds: setup.as_secs_f64(),
        stepping_wall_seconds: stepping.wall.as_secs_f64(),
        stepping_cpu_seconds: stepping.cpu,
        output_wall_seconds: writing.as_secs_f64(),
    };
    let json = serde_json::to_string_pretty(&timing).expect("plain numbers serialise");
    fs::write(out.join("run.json"), json + "\n").context("cannot write run.json")?;
    eprintln!(
        "t = {} s in {} steps: {:.3} s of wall clock stepping ({:.4} simulated s per wall s), \
         {:.3} s writing frames, {:.3} s setting up",
        format_number(timing.simulated_seconds, 6),
        timing.steps,
        timing.stepping_wall_seconds,
        timing.simulated_seconds / timing.stepping_wall_seconds.max(1e-9),
        timing.output_wall_seconds,
        timing.setup_wall_seconds,
    );
    Ok(())
}

/// Wall clock and process CPU time summed over the spans between `start` and
/// `stop`.
#[derive(Default)]
struct Clock {
    wall: Duration,
    /// Seconds, all threads.
    cpu: f64,
    since: Option<(Instant, Option<f64>)>,
}

impl Clock {
    fn start(&mut self) {
        self.since = Some((Instant::now(), process_cpu_seconds()));
    }

    fn stop(&mut self) {
        if let Some((t0, cpu0)) = self.since.take() {
            self.wall += t0.elapsed();
            if let (Some(a), Some(b)) = (cpu0, process_cpu_seconds()) {
                self.cpu += b - a;
            }
        }
    }
}

/// Where a `flot run` spent its wall clock (`run.json`), seconds.
#[derive(serde::Serialize)]
struct Timing {
    /// Simulated time reached.
    simulated_seconds: f64,
    /// Solver steps taken.
    steps: u64,
    /// Worker threads of the run's pool.
    threads: usize,
    /// The whole run, from reading the scene to the last file.
    total_wall_seconds: f64,
    /// Reading the scene, building the simulation and the thread pool,
    /// creating the output directory and its first files.
    setup_wall_seconds: f64,
    /// Stepping alone (`advance_to` / `step` calls).
    stepping_wall_seconds: f64,
    /// The process's CPU time (user + system) over the same calls, all
    /// threads; read to 10 ms at each end of every stretch between frames;
    /// 0 where /proc/self/stat is not readable.
    stepping_cpu_seconds: f64,
    /// Writing the frames' files and the statistics rows.
    output_wall_seconds: f64,
}

/// Writes `x,y,vx,vy,density,pressure` (SI units), one row per particle in id order.
fn write_particles(sim: &Simulation, path: &Path) -> Result<()> {
    let mut f = BufWriter::new(
        File::create(path).with_context(|| format!("cannot create {}", path.display()))?,
    );
    writeln!(f, "x,y,vx,vy,density,pressure")?;
    if let Some(p) = sim.particles() {
        let mut idx: Vec<usize> = (0..p.len()).collect();
        // Ids are unique: an unstable sort gives the same order.
        idx.sort_unstable_by_key(|&i| p.id[i]);
        // The rows formatted in parallel, a block per task, and written in
        // order: the same bytes. Formatting the floats is the cost (a 100k
        // frame took 95 ms on one thread).
        let blocks: Vec<Vec<u8>> = idx
            .par_chunks(4096)
            .map(|rows| {
                let mut buf = Vec::with_capacity(rows.len() * 64);
                for &i in rows {
                    let (x, v) = (p.position[i], p.velocity[i]);
                    writeln!(
                        buf,
                        "{},{},{},{},{},{}",
                        x.x, x.y, v.x, v.y, p.density[i], p.pressure[i]
                    )
                    .expect("writing into memory does not fail");
                }
                buf
            })
            .collect();
        for b in &blocks {
            f.write_all(b)?;
        }
    }
    f.flush()?;
    Ok(())
}

/// Writes `x,y,u,v,p,smoke,solid` (SI units) at every cell centre, row by row
/// from the bottom left: velocity averaged from the cell's faces, `solid` the
/// solid fraction 1 − s.
fn write_grid(sim: &Simulation, path: &Path) -> Result<()> {
    let mut f = BufWriter::new(
        File::create(path).with_context(|| format!("cannot create {}", path.display()))?,
    );
    writeln!(f, "x,y,u,v,p,smoke,solid")?;
    if let Some(g) = sim.grid() {
        for j in 0..g.ny {
            for i in 0..g.nx {
                let (x, vel, c) = (g.cell_center(i, j), g.cell_velocity(i, j), g.index(i, j));
                writeln!(
                    f,
                    "{},{},{},{},{},{},{}",
                    x.x,
                    x.y,
                    vel.x,
                    vel.y,
                    g.pressure[c],
                    g.smoke[c],
                    1.0 - g.solid[c]
                )?;
            }
        }
    }
    f.flush()?;
    Ok(())
}
