//! `viewdex render`: one model, one viewpoint (or the whole pose grid as a
//! contact sheet), depth or RGB, to PNG.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use viewdex::camera::{GridSpec, Viewpoint};
use viewdex::mesh::{self, Axes, Axis, LoadOptions};
use viewdex::render::{
    framing, image_io, select_renderer, Background, CpuRenderer, GpuOptions, Renderer,
    RendererChoice, RgbImage, Shading,
};

/// What to render.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Linear camera depth (16-bit PNG, or 8-bit with --depth-vis).
    Depth,
    /// Lambert-shaded colour (RGB8 PNG).
    Rgb,
}

/// Flags of `viewdex render` (boxed: they are many, the other subcommands' few).
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub flags: Box<Flags>,
}

/// The flags themselves.
#[derive(clap::Args, Debug)]
#[command(after_help = "Examples:\n  \
    viewdex render chair.obj --azimuth 30 --elevation 15 -o chair.png\n  \
    viewdex render chair.obj --azimuth 30 --elevation 15 --depth-vis -o chair-vis.png\n  \
    viewdex render chair.obj --azimuth 200 --elevation 10 --mode rgb --background 40,40,40 -o c.png\n  \
    viewdex render chair.obj --grid --grid-spec az=30,el=0:60:30 --depth-vis -o sheet.png\n  \
    viewdex render --annotations crops/annotations.jsonl --object-turn 180 --size 64 -o twins/")]
pub struct Flags {
    /// Model file: OBJ (+MTL), glTF 2.0 or GLB.
    #[arg(required_unless_present = "annotations")]
    pub model: Option<PathBuf>,
    /// Azimuth in degrees (0 = the object's front).
    #[arg(long, allow_hyphen_values = true, required_unless_present_any = ["grid", "annotations"])]
    pub azimuth: Option<f64>,
    /// Elevation in degrees (positive = from above).
    #[arg(long, allow_hyphen_values = true, required_unless_present_any = ["grid", "annotations"])]
    pub elevation: Option<f64>,
    /// In-plane rotation in degrees (Pascal3D+ theta).
    #[arg(long, allow_hyphen_values = true, default_value_t = 0.0)]
    pub theta: f64,
    /// Camera distance in object units (the model is normalised to a longest side of 1);
    /// default: the grid spec's distance.
    #[arg(long)]
    pub distance: Option<f64>,
    /// Output side in pixels (square, framed like a detector crop).
    #[arg(long, default_value_t = 128)]
    pub size: u32,
    /// Margin on each side as a fraction of the size.
    #[arg(long, default_value_t = framing::DEFAULT_MARGIN)]
    pub margin: f64,
    /// What to render: linear depth or shaded colour.
    #[arg(long, value_enum, default_value_t = Mode::Depth)]
    pub mode: Mode,
    /// Which renderer: `auto` takes a hardware GPU, else the faster of wgpu (software) and the CPU rasterizer.
    #[arg(long, value_enum, default_value_t = super::values::RendererArg::Auto)]
    pub renderer: super::values::RendererArg,
    /// Render every viewpoint of the grid into one contact sheet (one row per elevation, lowest at the top; azimuth grows to the right).
    #[arg(long)]
    pub grid: bool,
    /// Pose grid, e.g. `az=10,el=-20:60:10,theta=0,dist=3`.
    #[arg(long, default_value = "az=10,el=-20:60:10,theta=0,dist=3")]
    pub grid_spec: String,
    /// Direction towards the light in the camera frame (x right, y down, z forward).
    #[arg(long, allow_hyphen_values = true, default_value = "-0.3,-0.5,-1")]
    pub light_dir: String,
    /// Ambient light strength.
    #[arg(long, default_value_t = 0.3)]
    pub ambient: f32,
    /// Diffuse (Lambert) strength.
    #[arg(long, default_value_t = 0.75)]
    pub diffuse: f32,
    /// RGB background: `r,g,b` (0-255) or a PNG file stretched to the output.
    #[arg(long, default_value = "255,255,255")]
    pub background: String,
    /// Source up axis (+x, -x, +y, -y, +z, -z); default ShapeNet's +y.
    #[arg(long, allow_hyphen_values = true, default_value = "+y")]
    pub up: String,
    /// Source front axis; default ShapeNet's -z.
    #[arg(long, allow_hyphen_values = true, default_value = "-z")]
    pub front: String,
    /// Depth mode: write an 8-bit picture for humans (near white, far dark, background black).
    #[arg(long)]
    pub depth_vis: bool,
    /// Depth mode: 16-bit PNG units per object unit (max depth = 65535 / scale).
    #[arg(long, default_value_t = image_io::DEPTH_PNG_SCALE)]
    pub depth_scale: f64,
    /// Keep triangles facing away from the camera (for open or badly wound meshes).
    #[arg(long)]
    pub no_cull: bool,
    /// Render each crop of an annotations JSONL (`gen-queries`, Blender) again: its model's
    /// depth under the crop's own K, R, t (the object turned by --object-turn about its up
    /// axis), at --size px, into the folder --output as NNNNNN.png (the record's line).
    /// Existing files are kept, so a killed run resumes.
    #[arg(long, conflicts_with_all = ["model", "grid", "azimuth", "elevation"])]
    pub annotations: Option<PathBuf>,
    /// With --annotations: degrees the object is turned about its own up axis (+Z) before
    /// rendering (180: the front–back twin of the annotated pose).
    #[arg(
        long,
        allow_hyphen_values = true,
        default_value_t = 0.0,
        requires = "annotations"
    )]
    pub object_turn: f64,
    /// Output PNG (the output folder with --annotations).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
}

/// The renderer for a `--renderer` choice: the one place the GPU renderer
/// is chosen (`auto` probes both on machines without a hardware GPU).
pub fn make_renderer(choice: RendererChoice, cull_backfaces: bool) -> Result<Box<dyn Renderer>> {
    // The GPU pipelines fix their cull mode up front, so they cannot skip
    // culling for open meshes as the CPU renderer does: leave it off there.
    let gpu = GpuOptions::default();
    select_renderer(choice, gpu, || {
        Ok(Box::new(CpuRenderer {
            cull_backfaces,
            ..Default::default()
        }))
    })
    .with_context(|| format!("cannot set up the {choice} renderer"))
}

/// An axis flag (`mesh::axes`'s `Axis::from_str`), in this command's words.
fn parse_axis(s: &str) -> Result<Axis> {
    s.parse().map_err(|_| {
        anyhow::anyhow!(
            "`{}` is not an axis (+x, -x, +y, -y, +z, -z)",
            s.trim().to_ascii_lowercase()
        )
    })
}

fn parse_floats<const N: usize>(s: &str, what: &str) -> Result<[f64; N]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("{what} `{s}` must be {N} comma-separated numbers"))?;
    if v.len() != N || v.iter().any(|x| !x.is_finite()) {
        bail!("{what} `{s}` must be {N} comma-separated finite numbers");
    }
    Ok(std::array::from_fn(|i| v[i]))
}

fn parse_background(s: &str) -> Result<Background> {
    if let Ok(c) = parse_floats::<3>(s, "background") {
        if c.iter().any(|v| !(0.0..=255.0).contains(v)) {
            bail!("background colour `{s}` must have channels in 0..=255");
        }
        return Ok(Background::Color(c.map(|v| v.round() as u8)));
    }
    let img = image_io::read_rgb_png(Path::new(s))
        .with_context(|| format!("background `{s}` is neither r,g,b nor a readable PNG"))?;
    Ok(Background::Image(img))
}

pub fn run(args: Args) -> Result<i32> {
    let args = *args.flags;
    if let Some(a) = &args.annotations {
        return super::render_annotations::run(a, &args);
    }
    let Some(model_path) = &args.model else {
        bail!("a model file is needed without --annotations");
    };
    let grid = GridSpec::parse(&args.grid_spec).context("--grid-spec")?;
    let up = parse_axis(&args.up).context("--up")?;
    let front = parse_axis(&args.front).context("--front")?;
    let Ok(axes) = Axes::new(up, front) else {
        bail!(
            "--up {} and --front {} must be perpendicular",
            args.up,
            args.front
        );
    };
    if args.size == 0 || args.size > 16384 {
        bail!("--size {} must be in 1..=16384", args.size);
    }
    // The whole sheet is held in memory: refuse what cannot fit rather than abort.
    let n_views = if args.grid { grid.len() } else { 1 };
    let bytes = n_views as u128 * args.size as u128 * args.size as u128 * 4;
    if bytes > 4 << 30 {
        bail!(
            "{n_views} views of {s}×{s} px need {:.1} GiB: use a coarser --grid-spec or a smaller --size",
            bytes as f64 / (1u64 << 30) as f64,
            s = args.size
        );
    }
    for (name, v) in [("--ambient", args.ambient), ("--diffuse", args.diffuse)] {
        if !(v.is_finite() && v >= 0.0) {
            bail!("{name} {v} must be a finite number ≥ 0");
        }
    }
    if !(args.margin.is_finite() && (0.0..0.5).contains(&args.margin)) {
        bail!("--margin {} must be in [0, 0.5)", args.margin);
    }
    let distance = args.distance.unwrap_or(grid.distance);
    if !(distance.is_finite() && distance > 0.0) {
        bail!("--distance {distance} must be positive");
    }
    let viewpoints: Vec<Viewpoint> = if args.grid {
        (0..grid.len())
            .map(|i| Viewpoint {
                distance,
                ..grid.viewpoint(i)
            })
            .collect()
    } else {
        let (Some(a), Some(e)) = (args.azimuth, args.elevation) else {
            bail!("--azimuth and --elevation are needed without --grid");
        };
        if !(a.is_finite() && e.is_finite() && args.theta.is_finite()) || e.abs() > 90.0 {
            bail!("angles must be finite and the elevation within -90..90 (got {e})");
        }
        vec![Viewpoint {
            azimuth: a.to_radians(),
            elevation: e.to_radians(),
            theta: args.theta.to_radians(),
            distance,
        }]
    };
    let rgb = args.mode == Mode::Rgb;
    let shading = if rgb {
        let l = parse_floats::<3>(&args.light_dir, "--light-dir")?;
        Some(Shading {
            light_dir: l.map(|v| v as f32),
            diffuse: args.diffuse,
            ambient: args.ambient,
            background: parse_background(&args.background)?,
        })
    } else {
        None
    };

    let model = mesh::load(
        model_path,
        &LoadOptions {
            axes,
            load_textures: rgb,
            ..Default::default()
        },
    )
    .with_context(|| format!("loading {}", model_path.display()))?;
    let cameras = viewpoints
        .iter()
        .map(|v| framing::frame_viewpoint(&model.mesh, v, args.size, args.margin))
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("framing {}", model_path.display()))?;
    let renderer = make_renderer(args.renderer.into(), !args.no_cull)?;
    let started = Instant::now();
    let out = &args.output;
    let s = args.size as usize;
    let cols = if args.grid {
        grid.n_azimuth() * grid.n_theta()
    } else {
        1
    };
    let sep = if args.grid { 2 } else { 0 };
    let ctx = || format!("rendering {}", model_path.display());
    let what = if let Some(shading) = &shading {
        let imgs = renderer
            .rgb(&model.mesh, &cameras, shading)
            .with_context(ctx)?;
        let tiles: Vec<&[u8]> = imgs.iter().map(|i| i.data.as_slice()).collect();
        let (w, h, data) = image_io::contact_sheet(&tiles, s, s, 3, cols, sep, 128u8);
        let sheet = RgbImage {
            width: w as u32,
            height: h as u32,
            data,
        };
        image_io::write_rgb_png(out, &sheet)?;
        format!("rgb {w}x{h}")
    } else {
        let imgs = renderer.depth(&model.mesh, &cameras).with_context(ctx)?;
        if args.depth_vis {
            let vis: Vec<Vec<u8>> = imgs.iter().map(image_io::depth_vis).collect();
            let tiles: Vec<&[u8]> = vis.iter().map(|v| v.as_slice()).collect();
            let (w, h, data) = image_io::contact_sheet(&tiles, s, s, 1, cols, sep, 128u8);
            image_io::write_gray_png(out, w as u32, h as u32, &data)?;
            format!("depth-vis {w}x{h}")
        } else {
            let vals = imgs
                .iter()
                .map(|d| image_io::depth_to_u16(d, args.depth_scale))
                .collect::<Result<Vec<_>, _>>()
                .map_err(anyhow::Error::msg)
                .with_context(|| format!("writing {}", out.display()))?;
            let tiles: Vec<&[u16]> = vals.iter().map(|v| v.as_slice()).collect();
            // Separators hold 0 (background) so the sheet stays a valid depth map.
            let (w, h, data) = image_io::contact_sheet(&tiles, s, s, 1, cols, sep, 0u16);
            image_io::write_u16_png(out, w as u32, h as u32, &data, Some(args.depth_scale))?;
            format!("depth16 {w}x{h} (1 unit = {})", args.depth_scale)
        }
    };
    println!(
        "wrote {} ({what}, {} view{}, {}, {:.1} ms)",
        out.display(),
        cameras.len(),
        if cameras.len() == 1 { "" } else { "s" },
        renderer.name(),
        started.elapsed().as_secs_f64() * 1e3
    );
    Ok(0)
}
