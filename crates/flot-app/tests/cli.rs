//! End-to-end tests of the `flot` command line: outputs and error handling.

use std::path::PathBuf;
use std::process::{Command, Output};

fn flot(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_flot"))
        .args(args)
        .output()
        .expect("the flot binary runs")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("flot-cli-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

#[test]
fn scenes_lists_every_builtin() {
    let o = flot(&["scenes"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    for name in [
        "dam-break",
        "hydrostatic",
        "random",
        "drop",
        "lid-cavity",
        "wind-tunnel",
        "paint",
        "taylor-green",
        "poiseuille",
    ] {
        assert!(
            text.lines().any(|l| l.starts_with(name)),
            "{name} missing from:\n{text}"
        );
    }
}

#[test]
fn scene_prints_complete_toml_that_round_trips() {
    let o = flot(&["scene", "dam-break", "--set", "solver.viscosity=0.01"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    for key in [
        "sound_speed",
        "smoothing_ratio",
        "collision_damping",
        "viscosity = 0.01",
    ] {
        assert!(text.contains(key), "`{key}` missing from printed scene");
    }
    let dir = tmp("roundtrip");
    let file = dir.join("s.toml");
    std::fs::write(&file, &text).expect("write");
    let again = flot(&["scene", file.to_str().expect("utf8 path")]);
    assert!(again.status.success());
    assert_eq!(String::from_utf8_lossy(&again.stdout), text);
}

#[test]
fn run_writes_scene_stats_frames_and_particles() {
    let dir = tmp("run");
    let o = flot(&[
        "run",
        "hydrostatic",
        "--until",
        "0.01",
        "--every",
        "0.005",
        "--out",
        dir.to_str().expect("utf8 path"),
        "--threads",
        "1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stats = std::fs::read_to_string(dir.join("stats.csv")).expect("stats.csv");
    assert!(stats.starts_with("t,step,dt,particles,kinetic_energy,"));
    assert!(stats.contains("max_density_error,mean_density_error"));
    assert_eq!(stats.lines().count(), 1 + 3, "frames at t = 0, 0.005, 0.01");
    let frames = std::fs::read_to_string(dir.join("frames.csv")).expect("frames.csv");
    assert!(frames.starts_with("frame,t,file\n0,0,particles/000000.csv"));
    let last = std::fs::read_to_string(dir.join("particles/000002.csv")).expect("last frame");
    let mut lines = last.lines();
    assert_eq!(lines.next(), Some("x,y,vx,vy,density,pressure"));
    assert_eq!(lines.count(), 625, "every particle written");
    let scene = std::fs::read_to_string(dir.join("scene.toml")).expect("scene.toml");
    assert!(scene.contains("name = \"hydrostatic\""));
    // run.json: where the wall clock went, its parts within the whole.
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).expect("run.json"))
            .expect("run.json is JSON");
    let num = |k: &str| timing[k].as_f64().expect(k);
    assert_eq!(num("simulated_seconds"), 0.01);
    let last_step: f64 = stats
        .lines()
        .last()
        .expect("rows")
        .split(',')
        .nth(1)
        .expect("step")
        .parse()
        .expect("a number");
    assert_eq!(num("steps"), last_step, "the steps of stats.csv");
    assert_eq!(num("threads"), 1.0);
    let parts =
        num("setup_wall_seconds") + num("stepping_wall_seconds") + num("output_wall_seconds");
    assert!(num("stepping_wall_seconds") > 0.0 && num("output_wall_seconds") > 0.0);
    assert!(parts <= num("total_wall_seconds"), "{timing}");
}

#[test]
fn grid_run_writes_cells_and_projection_stats() {
    let dir = tmp("grid");
    let o = flot(&[
        "run",
        "lid-cavity",
        "--set",
        "solver.resolution=16",
        "--until",
        "0.2",
        "--every",
        "0.1",
        "--out",
        dir.to_str().expect("utf8 path"),
        "--threads",
        "1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        !dir.join("particles").exists(),
        "no particle files for a grid"
    );
    let frames = std::fs::read_to_string(dir.join("frames.csv")).expect("frames.csv");
    assert!(frames.starts_with("frame,t,file\n0,0,grid/000000.csv"));
    assert_eq!(frames.lines().count(), 1 + 3, "frames at t = 0, 0.1, 0.2");
    let stats = std::fs::read_to_string(dir.join("stats.csv")).expect("stats.csv");
    let header: Vec<&str> = stats.lines().next().expect("header").split(',').collect();
    let last: Vec<f64> = stats
        .lines()
        .last()
        .expect("rows")
        .split(',')
        .map(|x| x.parse().expect("number"))
        .collect();
    let col = |name: &str| {
        let k = header.iter().position(|h| *h == name).expect(name);
        last[k]
    };
    assert!(col("pressure_iterations") >= 1.0, "the pressure was solved");
    // Lid speed 1, h = 1/16: the tolerance solver leaves |∇·u| far below U/h.
    assert!(
        col("max_divergence") < 1e-3 * 16.0,
        "{}",
        col("max_divergence")
    );
    let cells = std::fs::read_to_string(dir.join("grid/000002.csv")).expect("last frame");
    let mut lines = cells.lines();
    assert_eq!(lines.next(), Some("x,y,u,v,p,smoke,solid"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().expect("number")).collect())
        .collect();
    assert_eq!(rows.len(), 16 * 16, "one row per cell");
    assert_eq!(
        &rows[0][..2],
        &[1.0 / 32.0, 1.0 / 32.0],
        "first cell centre"
    );
    let top: f64 = rows[16 * 15..].iter().map(|r| r[2]).sum::<f64>() / 16.0;
    let bottom: f64 = rows[..16].iter().map(|r| r[2]).sum::<f64>() / 16.0;
    assert!(top > 0.1, "the lid drags the top row: mean u {top}");
    assert!(
        bottom < 0.0,
        "the return flow runs along the bottom: mean u {bottom}"
    );
}

#[test]
fn flip_run_writes_particles_and_grid() {
    let dir = tmp("flip");
    let o = flot(&[
        "run",
        "flip-tank",
        "--set",
        "solver.resolution=32",
        "--until",
        "0.1",
        "--every",
        "0.05",
        "--out",
        dir.to_str().expect("utf8 path"),
        "--threads",
        "1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let frames = std::fs::read_to_string(dir.join("frames.csv")).expect("frames.csv");
    assert!(frames.starts_with("frame,t,file\n0,0,particles/000000.csv"));
    let particles = std::fs::read_to_string(dir.join("particles/000002.csv")).expect("particles");
    let mut lines = particles.lines();
    assert_eq!(lines.next(), Some("x,y,vx,vy,density,pressure"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().expect("number")).collect())
        .collect();
    assert!(rows.len() > 1000, "{} particles", rows.len());
    // Densities near the rest density and pressures positive somewhere below the surface.
    let mean_rho = rows.iter().map(|r| r[4]).sum::<f64>() / rows.len() as f64;
    assert!(
        mean_rho > 700.0 && mean_rho < 1100.0,
        "mean density {mean_rho}"
    );
    assert!(
        rows.iter().any(|r| r[5] > 1000.0),
        "hydrostatic pressure present"
    );
    let cells = std::fs::read_to_string(dir.join("grid/000002.csv")).expect("grid frame");
    assert_eq!(cells.lines().next(), Some("x,y,u,v,p,smoke,solid"));
    assert_eq!(cells.lines().count(), 1 + 32 * 16, "one row per cell");
    let stats = std::fs::read_to_string(dir.join("stats.csv")).expect("stats.csv");
    let last = stats.lines().last().expect("rows");
    let iterations: f64 = last
        .split(',')
        .next_back()
        .expect("column")
        .parse()
        .expect("number");
    assert!(iterations >= 1.0, "the pressure was solved");
}

#[test]
fn sph_scene_switches_to_flip_from_the_command_line() {
    let o = flot(&[
        "scene",
        "dam-break",
        "--set",
        "solver.kind=flip",
        "--set",
        "solver.flip_ratio=0.95",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("kind = \"flip\""), "{text}");
    assert!(text.contains("flip_ratio = 0.95"), "{text}");
    assert!(text.contains("width = 1.0"), "the block is kept: {text}");
}

#[test]
fn bench_flip_reports_steps_per_second() {
    let o = flot(&[
        "bench",
        "flip",
        "--particles",
        "2000",
        "--steps",
        "5",
        "--warmup",
        "1",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    let v: serde_json::Value = serde_json::from_str(&text).expect("json");
    assert_eq!(v["solver"], "flip");
    assert!(v["steps_per_second"].as_f64().expect("number") > 0.0);
    let n = v["particles"].as_u64().expect("count");
    assert!(
        (1500..=2500).contains(&n),
        "{n} particles for --particles 2000"
    );
}

/// `--repeat 3`: three runs of the same steps, reported with each run's
/// throughput, the report being the median run's.
#[test]
fn bench_repeat_reports_every_run_and_the_median() {
    let o = flot(&[
        "bench",
        "sph",
        "--particles",
        "1000",
        "--steps",
        "3",
        "--warmup",
        "1",
        "--repeat",
        "3",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    let mut runs: Vec<f64> = v["repeats"]
        .as_array()
        .expect("repeats")
        .iter()
        .map(|r| r.as_f64().expect("number"))
        .collect();
    assert_eq!(runs.len(), 3);
    assert!(runs.iter().all(|&r| r > 0.0), "{runs:?}");
    runs.sort_by(f64::total_cmp);
    assert_eq!(v["particle_steps_per_second"].as_f64(), Some(runs[1]));
}

/// After the warm-up every buffer is sized: 500 more steps add no resident
/// memory beyond allocator noise (a leak of 2 KB per step, a fifth of one
/// field of the 2000 particles, would add 1 MB).
#[test]
#[cfg(target_os = "linux")]
fn bench_sph_memory_does_not_grow() {
    for density in ["summation", "continuity"] {
        let set = format!("solver.density_method={density}");
        let o = flot(&[
            "bench",
            "sph",
            "--particles",
            "2000",
            "--warmup",
            "50",
            "--steps",
            "500",
            "--threads",
            "1",
            "--set",
            &set,
            "--json",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
        assert_eq!(v["method"], format!("WCSPH, {density} density"));
        let growth = v["rss_growth_kib"].as_f64().expect("measured on Linux");
        assert!(
            growth < 1024.0,
            "{density}: resident memory grew by {growth} KiB"
        );
    }
}

#[test]
fn same_seed_same_output() {
    let (a, b) = (tmp("det-a"), tmp("det-b"));
    for d in [&a, &b] {
        let o = flot(&[
            "run",
            "random",
            "--steps",
            "30",
            "--out",
            d.to_str().expect("utf8 path"),
            "--threads",
            "2",
        ]);
        assert!(o.status.success());
    }
    let fa = std::fs::read(a.join("particles/000001.csv")).expect("a");
    let fb = std::fs::read(b.join("particles/000001.csv")).expect("b");
    assert!(fa == fb, "same scene and seed must give identical files");
}

#[test]
fn bad_input_is_a_clear_error_not_a_panic() {
    let dir = tmp("bad");
    let bad_range = dir.join("gamma.toml");
    let text = String::from_utf8_lossy(&flot(&["scene", "hydrostatic"]).stdout)
        .replace("gamma = 7.0", "gamma = 50.0");
    std::fs::write(&bad_range, text).expect("write");
    let bad_syntax = dir.join("syntax.toml");
    std::fs::write(&bad_syntax, "name = \"x\"\n[domain\nwidth = 1").expect("write");
    let out = dir.join("o");
    let out = out.to_str().expect("utf8 path");
    let (r, s) = (
        bad_range.to_str().expect("utf8"),
        bad_syntax.to_str().expect("utf8"),
    );
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["run", "dam-break", "--until", "-1", "--out", out],
            "--until",
        ),
        (
            vec!["run", "dam-break", "--until", "nan", "--out", out],
            "--until",
        ),
        // Written as typed, not as 301 digits.
        (
            vec!["run", "dam-break", "--until", "1e300", "--out", out],
            "--until 1e300: allowed",
        ),
        (
            vec!["render", "dam-break", "--until", "1e300", "--out", out],
            "--until 1e300: allowed",
        ),
        (
            vec![
                "run",
                "dam-break",
                "--until",
                "1",
                "--every",
                "1e-300",
                "--out",
                out,
            ],
            "--every 1e-300: would write",
        ),
        (
            vec!["run", "dam-break", "--steps", "0", "--out", out],
            "--steps",
        ),
        (
            vec![
                "run",
                "dam-break",
                "--until",
                "1",
                "--every",
                "0",
                "--out",
                out,
            ],
            "--every",
        ),
        (
            vec![
                "run",
                "dam-break",
                "--until",
                "1",
                "--threads",
                "0",
                "--out",
                out,
            ],
            "--threads",
        ),
        (
            vec![
                "run",
                "dam-break",
                "--until",
                "1",
                "--set",
                "solver.viscosity=-1",
                "--out",
                out,
            ],
            "solver.viscosity",
        ),
        (
            vec![
                "run",
                "dam-break",
                "--until",
                "1",
                "--set",
                "nonsense",
                "--out",
                out,
            ],
            "--set",
        ),
        (
            vec![
                "run",
                "dam-break",
                "--until",
                "1",
                "--set",
                "solver.spacing=0",
                "--out",
                out,
            ],
            "solver.spacing",
        ),
        (
            vec![
                "run",
                "dam-break",
                "--until",
                "1",
                "--set",
                "domain.width=abc",
                "--out",
                out,
            ],
            "domain.width",
        ),
        (
            vec![
                "run",
                "dam-break",
                "--until",
                "1",
                "--set",
                "gravity.0=inf",
                "--out",
                out,
            ],
            "gravity.0",
        ),
        (
            vec!["run", "no-such-scene", "--until", "1", "--out", out],
            "no-such-scene",
        ),
        (
            vec!["run", "missing.toml", "--until", "1", "--out", out],
            "missing.toml",
        ),
        (vec!["run", r, "--until", "1", "--out", out], "solver.gamma"),
        (vec!["run", s, "--until", "1", "--out", out], "scene"),
        (vec!["run", "dam-break", "--out", out], "--until"),
        (
            vec!["scene", "dam-break", "--set", "blocks.3.x=1"],
            "blocks.3",
        ),
        (
            vec!["scene", "dam-break", "--set", "solver.kind=magic"],
            "solver.kind",
        ),
        (
            vec!["scene", "taylor-green", "--set", "solver.left.kind=wall"],
            "solver.left.kind",
        ),
        (
            vec!["scene", "poiseuille", "--set", "solver.method=dfsph"],
            "solver.periodic_x",
        ),
        (vec!["bench", "sph", "--particles", "0"], "--particles"),
        (vec!["bench", "sph", "--steps", "0"], "--steps"),
        (vec!["bench", "sph", "--repeat", "0"], "--repeat"),
        (
            vec!["bench", "sph", "--steps", "99999999999"],
            "1 ..= 10000000",
        ),
        (vec!["bench", "sph", "--warmup", "4000000000"], "--warmup"),
        (
            vec!["bench", "sph", "--set", "solver.density_reinit=-1"],
            "allowed 0 ..= 100000 steps, an integer",
        ),
        (vec!["bench", "grid", "--repeat", "2"], "--repeat"),
        (vec!["bench", "grid", "--n", "2"], "solver.resolution"),
        (vec!["bench", "grid", "--re", "-5"], "solver.re"),
        (vec!["bench", "flip", "--particles", "5"], "--particles"),
        (
            vec!["bench", "flip", "--set", "solver.flip_ratio=2"],
            "solver.flip_ratio",
        ),
        (
            vec![
                "run",
                "dam-break",
                "--steps",
                "1",
                "--format",
                "vtx",
                "--out",
                out,
            ],
            "--format",
        ),
        (vec!["open", "dam-break", "--threads", "0"], "--threads"),
        (vec!["open", "dam-break", "--threads", "5000"], "--threads"),
        (vec!["open", "dam-break", "--frame-cap", "0"], "--frame-cap"),
        (
            vec!["open", "dam-break", "--frame-cap", "1000"],
            "--frame-cap",
        ),
        (
            vec!["open", "dam-break", "--frame-cap", "-5"],
            "--frame-cap",
        ),
    ];
    for (args, needle) in &cases {
        let o = flot(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} must fail");
        assert!(
            err.contains(needle),
            "{args:?}: stderr does not name `{needle}`:\n{err}"
        );
        assert!(!err.contains("panicked"), "{args:?} panicked:\n{err}");
    }
}

/// The numbers of the `<DataArray>` named `name` in a VTK XML file.
fn vtk_array(text: &str, name: &str) -> Vec<f64> {
    let tag = format!("Name=\"{name}\"");
    let start = text.find(&tag).unwrap_or_else(|| panic!("no array {name}"));
    let body = &text[start..];
    let body =
        &body[body.find('>').expect("tag ends") + 1..body.find("</DataArray>").expect("closed")];
    body.split_whitespace()
        .map(|v| v.parse().expect("a number"))
        .collect()
}

/// The `x`-column values of a CSV file, by header name.
fn csv_column(text: &str, name: &str) -> Vec<f64> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let k = header.iter().position(|h| *h == name).expect("column");
    lines
        .map(|l| {
            l.split(',')
                .nth(k)
                .expect("field")
                .parse()
                .expect("a number")
        })
        .collect()
}

#[test]
fn vtk_files_hold_what_the_csv_files_hold_with_their_times() {
    let dir = tmp("vtk");
    let out = dir.to_str().expect("utf8 path");
    let o = flot(&[
        "run",
        "dam-break-flip",
        "--set",
        "solver.resolution=30",
        "--until",
        "0.1",
        "--every",
        "0.05",
        "--format",
        "csv,vtk",
        "--out",
        out,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |f: &str| std::fs::read_to_string(dir.join(f)).expect("written");
    let frames = read("frames.csv");
    let times = csv_column(&frames, "t");
    assert_eq!(times.len(), 3);
    for (series, ext, field, column) in [
        ("particles", "vtp", "density", "density"),
        ("grid", "vti", "pressure", "p"),
    ] {
        // The collection lists every frame with its simulated time.
        let pvd = read(&format!("{series}.pvd"));
        let listed: Vec<f64> = pvd
            .split("timestep=\"")
            .skip(1)
            .map(|s| s[..s.find('"').expect("quoted")].parse().expect("time"))
            .collect();
        assert_eq!(listed, times, "{series}.pvd");
        for k in 0..times.len() {
            let vtk = read(&format!("{series}/{k:06}.{ext}"));
            let csv = read(&format!("{series}/{k:06}.csv"));
            assert_eq!(
                vtk_array(&vtk, field),
                csv_column(&csv, column),
                "{series} {k}"
            );
        }
    }
    // Points in the order of the CSV rows, z = 0; one vertex per particle.
    let (vtp, csv) = (read("particles/000002.vtp"), read("particles/000002.csv"));
    let points = vtk_array(&vtp, "Points");
    let x = csv_column(&csv, "x");
    assert_eq!(points.len(), 3 * x.len());
    assert!(
        points
            .chunks(3)
            .zip(&x)
            .all(|(p, x)| p[0] == *x && p[2] == 0.0)
    );
    assert_eq!(vtk_array(&vtp, "offsets").len(), x.len());
    // The grid's extent covers the CSV cells, whose centres lie inside it.
    let vti = read("grid/000002.vti");
    let cells = csv_column(&read("grid/000002.csv"), "x").len();
    assert!(
        vti.contains("WholeExtent=\"0 30 0 18 0 0\""),
        "{}",
        &vti[..300]
    );
    assert_eq!(cells, 30 * 18);
    // Without csv, frames.csv names the VTK file.
    let only = tmp("vtk-only");
    let o = flot(&[
        "run",
        "lid-cavity",
        "--set",
        "solver.resolution=16",
        "--steps",
        "3",
        "--format",
        "vtk",
        "--out",
        only.to_str().expect("utf8 path"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let frames = std::fs::read_to_string(only.join("frames.csv")).expect("written");
    assert!(frames.contains("grid/000000.vti"), "{frames}");
    assert!(!only.join("grid/000000.csv").exists());
}

/// `flot validate --quick`: every case passes its quick tolerance, the report
/// lists each case and metric, and each plot it links is a real picture with
/// the simulation drawn in it.
#[test]
fn validate_quick_passes_and_writes_report_and_plots() {
    let dir = tmp("validate");
    let o = flot(&[
        "validate",
        "--quick",
        "--out",
        dir.to_str().expect("utf8 path"),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    eprintln!("{stdout}");
    assert!(
        o.status.success(),
        "validate --quick failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let report = std::fs::read_to_string(dir.join("report.md")).expect("report.md");
    let listed = flot(&["validate", "--list"]);
    let names: Vec<String> = String::from_utf8_lossy(&listed.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
        .collect();
    assert!(names.len() >= 5, "cases: {names:?}");
    for name in &names {
        assert!(
            report.contains(&format!("## {name}")),
            "{name} missing from the report"
        );
    }
    assert!(!report.contains("FAIL"), "{report}");
    let pngs: Vec<&str> = report
        .lines()
        .filter_map(|l| l.strip_prefix("![")?.split("](").nth(1)?.strip_suffix(')'))
        .collect();
    assert!(pngs.len() >= names.len(), "plots: {pngs:?}");
    for png in pngs {
        let img = image::open(dir.join(png))
            .unwrap_or_else(|e| panic!("{png}: {e}"))
            .to_rgb8();
        // The first simulation line's colour (PALETTE[0] in validate.rs) is there.
        let drawn = img.pixels().filter(|p| p.0 == [31, 119, 180]).count();
        assert!(drawn > 200, "{png}: {drawn} pixels of the simulation line");
    }
}

#[test]
fn validate_rejects_an_unknown_case_by_name() {
    let o = flot(&[
        "validate",
        "--quick",
        "--only",
        "nope",
        "--out",
        "/nonexistent/x",
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("unknown case `nope`") && err.contains("dam-break-sph"),
        "{err}"
    );
}
