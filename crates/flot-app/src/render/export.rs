//! `flot render`: runs a scene headless and writes PNG frames and an animated
//! GIF through the same rasterizer as the window.

use super::{ColorField, ColorRange, Image, RenderStyle, ViewTransform, rasterize};
use anyhow::{Context, Result, bail};
use flot::Simulation;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Arguments of `flot render`.
#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    /// Built-in scene name or path to a TOML file.
    pub scene: String,
    /// Override a field by dotted path, e.g. `--set solver.viscosity=0.02`.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub set: Vec<String>,
    /// Simulated time to reach (s).
    #[arg(long)]
    pub until: f64,
    /// Directory for the PNG frames (`frame_00000.png`, …).
    #[arg(long, default_value = "frames")]
    pub out: PathBuf,
    /// Frames per simulated second.
    #[arg(long, default_value_t = 30)]
    pub fps: u32,
    /// Also write an animated GIF here.
    #[arg(long)]
    pub gif: Option<PathBuf>,
    /// Image size in pixels, WIDTHxHEIGHT.
    #[arg(long, default_value = "800x480")]
    pub size: String,
    /// Field that sets the particle colour.
    #[arg(long, value_enum, default_value_t = ColorField::Speed)]
    pub color: ColorField,
    /// Fixed colour range MIN:MAX (default: automatic per frame).
    #[arg(long, value_name = "MIN:MAX")]
    pub range: Option<String>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Parses `WIDTHxHEIGHT`, each 16 ..= 4096 pixels.
pub fn parse_size(s: &str) -> Result<(usize, usize)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--size `{s}`: expected WIDTHxHEIGHT, e.g. 800x480"))?;
    let dim = |v: &str, what: &str| -> Result<usize> {
        let n: usize = v
            .trim()
            .parse()
            .with_context(|| format!("--size `{s}`: {what} `{v}` is not a whole number"))?;
        if !(16..=4096).contains(&n) {
            bail!("--size `{s}`: {what} {n} out of range, allowed 16 ..= 4096 pixels");
        }
        Ok(n)
    };
    Ok((dim(w, "width")?, dim(h, "height")?))
}

/// Parses `MIN:MAX` with MIN < MAX, both finite.
pub fn parse_range(s: &str) -> Result<ColorRange> {
    let (a, b) = s
        .split_once(':')
        .with_context(|| format!("--range `{s}`: expected MIN:MAX, e.g. 0:2"))?;
    let num = |v: &str| -> Result<f32> {
        let x: f32 = v
            .trim()
            .parse()
            .with_context(|| format!("--range `{s}`: `{v}` is not a number"))?;
        if !x.is_finite() {
            bail!("--range `{s}`: `{v}` is not finite");
        }
        Ok(x)
    };
    let (min, max) = (num(a)?, num(b)?);
    if min >= max {
        bail!("--range `{s}`: MIN must be below MAX");
    }
    Ok(ColorRange::Fixed { min, max })
}

/// Renders the current state of `sim` into a `width` × `height` image.
pub fn render_frame(sim: &Simulation, width: usize, height: usize, style: &RenderStyle) -> Image {
    let mut img = Image::new(width, height, super::BACKGROUND);
    let domain = sim.scene().domain.max();
    let margin = 0.03 * width.min(height) as f32;
    let view = ViewTransform::fit(
        domain,
        flot::Vec2::ZERO,
        width as f32,
        height as f32,
        margin,
    );
    rasterize(&mut img, &view, sim, style);
    img
}

/// Writes `img` as a PNG file.
pub fn write_png(img: &Image, path: &Path) -> Result<()> {
    image::save_buffer(
        path,
        &img.as_bytes(),
        img.width as u32,
        img.height as u32,
        image::ExtendedColorType::Rgba8,
    )
    .with_context(|| format!("cannot write `{}`", path.display()))
}

/// Executes `flot render`.
pub fn run(args: RenderArgs) -> Result<()> {
    crate::cli::check_until(args.until)?;
    if !(1..=240).contains(&args.fps) {
        bail!("--fps {}: allowed 1 ..= 240", args.fps);
    }
    let (width, height) = parse_size(&args.size)?;
    let range = match &args.range {
        Some(r) => parse_range(r)?,
        None => ColorRange::Auto,
    };
    let frames = (args.until * args.fps as f64).floor() as u64 + 1;
    if frames > 100_000 {
        bail!("{frames} frames requested (--until × --fps); at most 100000");
    }
    let scene = crate::cli::load_scene(&args.scene, &args.set)?;
    let mut sim = Simulation::new(scene)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create `{}`", args.out.display()))?;
    let style = RenderStyle {
        field: args.color,
        range,
        ..RenderStyle::default()
    };
    let mut gif = match &args.gif {
        Some(path) => {
            let file = File::create(path)
                .with_context(|| format!("cannot create `{}`", path.display()))?;
            let mut enc = gif::Encoder::new(BufWriter::new(file), width as u16, height as u16, &[])
                .context("cannot start the GIF")?;
            enc.set_repeat(gif::Repeat::Infinite)
                .context("cannot write the GIF")?;
            Some(enc)
        }
        None => None,
    };
    // GIF delays are in hundredths of a second.
    let delay = (100.0 / args.fps as f64).round().max(1.0) as u16;
    crate::cli::with_threads(args.threads, || -> Result<()> {
        for k in 0..frames {
            let t = k as f64 / args.fps as f64;
            sim.advance_to(t)
                .with_context(|| format!("while simulating frame {k} (t = {t:.4} s)"))?;
            let img = render_frame(&sim, width, height, &style);
            write_png(&img, &args.out.join(format!("frame_{k:05}.png")))?;
            if let Some(enc) = gif.as_mut() {
                let mut bytes = img.as_bytes();
                let mut frame =
                    gif::Frame::from_rgba_speed(width as u16, height as u16, &mut bytes, 10);
                frame.delay = delay;
                enc.write_frame(&frame).context("cannot write the GIF")?;
            }
        }
        Ok(())
    })??;
    eprintln!(
        "wrote {frames} frames to {}{}",
        args.out.display(),
        args.gif
            .as_ref()
            .map(|g| format!(" and {}", g.display()))
            .unwrap_or_default()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_flags_are_errors() {
        for s in ["800", "0x10", "10x10", "axb", "800x99999", "x", ""] {
            assert!(parse_size(s).is_err(), "{s}");
        }
        assert_eq!(parse_size("800x480").expect("valid"), (800, 480));
        for s in ["1", "2:1", "a:b", "nan:1", "1:1"] {
            assert!(parse_range(s).is_err(), "{s}");
        }
        assert!(parse_range("-1:2").is_ok());
    }

    #[test]
    fn render_writes_png_frames_and_gif() {
        let dir = std::env::temp_dir().join(format!("flot-render-test-{}", std::process::id()));
        let gif_path = dir.join("anim.gif");
        let args = RenderArgs {
            scene: "dam-break".into(),
            set: vec!["solver.spacing=0.05".into()],
            until: 0.1,
            out: dir.clone(),
            fps: 20,
            gif: Some(gif_path.clone()),
            size: "200x120".into(),
            color: ColorField::Pressure,
            range: None,
            threads: Some(1),
        };
        run(args).expect("render succeeds");
        let png = dir.join("frame_00002.png");
        let img = image::open(&png).expect("readable PNG").to_rgba8();
        assert_eq!(img.dimensions(), (200, 120));
        // Fluid pixels: neither the background nor the empty domain nor a wall.
        let is_fluid = |c: [u8; 4]| {
            c != super::super::BACKGROUND
                && c != super::super::DOMAIN_FILL
                && c != super::super::WALL
        };
        let fluid = img.pixels().filter(|p| is_fluid(p.0)).count();
        assert!(fluid > 500, "only {fluid} fluid pixels");
        // At t = 0.1 s the column still stands in the left fifth of the box.
        let left = img
            .enumerate_pixels()
            .filter(|(x, _, p)| *x < 60 && is_fluid(p.0))
            .count();
        assert!(
            left as f64 > 0.9 * fluid as f64,
            "{left} of {fluid} on the left"
        );
        assert!(std::fs::metadata(&gif_path).expect("gif written").len() > 100);
        std::fs::remove_dir_all(&dir).expect("clean up");
    }

    #[test]
    fn invalid_render_arguments_are_refused() {
        let base = || RenderArgs {
            scene: "dam-break".into(),
            set: vec![],
            until: 0.1,
            out: std::env::temp_dir().join("flot-never-written"),
            fps: 30,
            gif: None,
            size: "64x64".into(),
            color: ColorField::Speed,
            range: None,
            threads: Some(1),
        };
        let mut a = base();
        a.fps = 0;
        assert!(run(a).is_err());
        let mut a = base();
        a.until = f64::NAN;
        assert!(run(a).is_err());
        let mut a = base();
        a.size = "0x0".into();
        assert!(run(a).is_err());
        let mut a = base();
        a.scene = "no-such-scene".into();
        assert!(run(a).is_err());
    }
}
