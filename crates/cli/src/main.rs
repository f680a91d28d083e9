//! `brickcast`: a thin command line over the brickcast libraries.
#![deny(unsafe_code)]

/// `println!` that ends the program quietly when stdout is closed (`brickcast info X | head -1`), as Unix
/// tools do, instead of panicking on the broken pipe.
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = writeln!(std::io::stdout().lock(), $($t)*) {
            $crate::stdout_failed(e);
        }
    }};
}

mod bench;
mod image_out;
mod input;

use anyhow::{Context, Result};
use brickcast_accel::ClassifyMode;
use brickcast_render::{
    BlendMode, Camera, ClipPlane, Crop, CropSpace, GradientCache, GradientFilter, Isa,
    LabelDisplay, LabelEntry, Labels, Projection, RenderRequest, Renderer, Skip, TfSpec,
    TransferFunction, Variants, Window, Zoom,
};
use brickcast_volume::Volume;
use clap::builder::TypedValueParser;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// CPU volume rendering of large medical scans (Grimm et al.'s bricked ray caster).
#[derive(Parser)]
#[command(name = "brickcast", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scan to a PNG or JPEG image.
    Render(RenderArgs),
    /// Describe a scan: format, geometry, values, bricks and acceleration memory.
    Info(InfoArgs),
    /// Reproduce the paper's experiments on a scan.
    Bench(bench::BenchArgs),
    /// Write a scan as MetaImage (.mha) or NRRD (.nrrd) in data units, for other tools.
    Convert(ConvertArgs),
    /// Print a transfer function (a preset or a file) as JSON, in the documented format.
    Tf(TfArgs),
    /// Serve an interactive viewer in the browser (loopback only unless --host says otherwise).
    View(ViewCmd),
}

#[derive(Args)]
struct TfArgs {
    /// A preset (ct-bone, ct-soft-tissue, ct-vessels, mr-default) or a JSON file.
    name: String,
}

#[derive(Args)]
struct ConvertArgs {
    #[command(flatten)]
    input: input::InputArgs,
    /// Output file: .mha or .nrrd.
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Args)]
struct ViewCmd {
    #[command(flatten)]
    input: input::InputArgs,
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1")]
    host: std::net::IpAddr,
    /// Port to listen on (0 = any free port).
    #[arg(long, default_value_t = 8080)]
    port: u16,
    /// Folder whose scans the page may open (nothing outside it is readable).
    #[arg(long)]
    root: Option<PathBuf>,
    /// A DNS name the viewer is reached under besides IP addresses and `localhost` (repeatable); the page must
    /// come from the same name and port.
    #[arg(long = "allow-host", value_name = "NAME")]
    allow_hosts: Vec<String>,
    /// A label volume (segmentation) of the scan, placed by world coordinates; the page lists its labels
    /// (the page can also open one under `--root`).
    #[arg(long, value_name = "FILE")]
    labels: Option<PathBuf>,
    /// Names and colours of the labels: a JSON table or a 3D Slicer colour table.
    #[arg(long, value_name = "FILE", requires = "labels")]
    label_colors: Option<PathBuf>,
}

#[derive(Args, Clone)]
pub(crate) struct InfoArgs {
    #[command(flatten)]
    input: input::InputArgs,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// A clap parser for an enum of the render request, by its serde names ([`Variants::NAMES`]).
fn variant<T: Variants + Send + Sync>() -> impl clap::builder::TypedValueParser<Value = T> {
    clap::builder::PossibleValuesParser::new(T::NAMES)
        .map(|s: String| T::parse_name(&s).expect("clap admits only the names"))
}

/// Options shared by `render` and `bench`: the fields of the render request that are not the camera.
#[derive(Args, Clone)]
pub(crate) struct ViewArgs {
    /// Image size, WxH pixels.
    #[arg(long, default_value = "512x512", value_parser = parse_size)]
    pub size: (u32, u32),
    /// Transfer function: a preset (ct-bone, ct-soft-tissue, ct-vessels, mr-default) or a JSON file.
    #[arg(long, default_value = "ct-bone")]
    pub tf: String,
    /// Object sample distance, voxels.
    #[arg(long, default_value_t = 0.5, allow_hyphen_values = true)]
    pub step: f32,
    /// Gradient filter.
    #[arg(long, default_value = "neumann", value_parser = variant::<GradientFilter>())]
    pub gradient: GradientFilter,
    /// Turn shading off.
    #[arg(long)]
    pub no_shading: bool,
    /// Classification order.
    #[arg(long, default_value = "post", value_parser = variant::<ClassifyMode>())]
    pub classification: ClassifyMode,
    /// How samples make a pixel: compositing, maximum / minimum / average intensity projection (MIP,
    /// MinIP, AIP) of the data values, or the shaded isosurface at `--iso`.
    #[arg(long, default_value = "composite", value_parser = variant::<BlendMode>())]
    pub mode: BlendMode,
    /// Grey window of the projections, LEVEL,WIDTH in data units (e.g. 300,1200 for CT angiography);
    /// without it a projection shows the transfer function's colour and opacity at each ray's value.
    #[arg(long, value_parser = parse_window, allow_hyphen_values = true, value_name = "LEVEL,WIDTH")]
    pub window: Option<Window>,
    /// The iso value of `--mode isosurface`, data units (HU for CT; e.g. 300 for bone).
    #[arg(long, allow_hyphen_values = true, value_name = "VALUE")]
    pub iso: Option<f64>,
    /// Crop box X0:X1,Y0:Y1,Z0:Z1 in patient coordinates (LPS, mm), or in voxel indices with the prefix
    /// `vox:` (e.g. `vox:0:511,0:380,0:274` removes the rows behind y = 380): only what lies inside is
    /// rendered.
    #[arg(long, value_parser = parse_crop, allow_hyphen_values = true, value_name = "X0:X1,Y0:Y1,Z0:Z1")]
    pub crop: Option<Crop>,
    /// Clip plane NX,NY,NZ,D in patient coordinates (LPS, mm): keeps the points p with N·p ≥ D (the normal
    /// points into the kept half). Up to six.
    #[arg(long, value_parser = parse_clip, allow_hyphen_values = true, value_name = "NX,NY,NZ,D")]
    pub clip: Vec<ClipPlane>,
    /// Seed of the per-pixel jitter of each ray's first sample (a fraction of a step; removes the
    /// wood-grain rings of a fixed sampling lattice, reproducibly: the same seed gives the same image).
    #[arg(long, default_value_t = brickcast_render::request::DEFAULT_JITTER_SEED, value_name = "SEED")]
    pub jitter: u64,
    /// No jitter: every ray's first sample at its entry into the volume.
    #[arg(long)]
    pub no_jitter: bool,
    /// Gradient-magnitude opacity G:F,G:F,… (gradient magnitude in data units per mm, factor 0..1 multiplying
    /// the opacity; VTK's gradient opacity), replacing the transfer function's: e.g. `0:0,60:1` keeps the
    /// boundaries between tissues and clears their homogeneous insides. `none` removes it.
    #[arg(long, value_parser = parse_gradient_opacity, value_name = "G:F,…")]
    pub gradient_opacity: Option<GradientPoints>,
    /// Gradient magnitude (data units per mm) below which shading fades to unshaded, so that noise in flat
    /// regions does not speckle (replaces the transfer function's `shading.min_gradient`).
    #[arg(long, value_name = "G")]
    pub min_gradient: Option<f32>,
    /// Camera projection: parallel rays (orthographic), or rays from one eye (perspective; see `--fov`,
    /// `--eye`).
    #[arg(long, default_value = "orthographic", value_parser = variant::<Projection>())]
    pub projection: Projection,
    /// Vertical field of view of the perspective projection, degrees.
    #[arg(long, default_value_t = brickcast_render::camera::DEFAULT_FOV, value_name = "DEG")]
    pub fov: f64,
    /// The perspective projection's eye X,Y,Z in patient coordinates (LPS, mm), inside the volume too (a
    /// fly-through: rays start at the eye); the view direction is `--azimuth`/`--elevation`. Without it the
    /// camera orbits the volume's centre at the distance `--zoom` gives.
    #[arg(long, value_parser = parse_eye, allow_hyphen_values = true, value_name = "X,Y,Z")]
    pub eye: Option<[f64; 3]>,
    /// A label volume (segmentation) to show over the scan: integer labels in any format the readers take
    /// (NIfTI, NRRD, MetaImage, DICOM), placed by world coordinates (each scan voxel takes the label of the
    /// nearest label voxel).
    #[arg(long, value_name = "FILE")]
    pub labels: Option<PathBuf>,
    /// Label colours, opacities and names: a JSON table or a 3D Slicer colour table (`value name r g b a`).
    /// Labels it does not list get the default palette.
    #[arg(long, value_name = "FILE", requires = "labels")]
    pub label_colors: Option<PathBuf>,
    /// How the labels show: the scan coloured by label, the scan masked to the shown labels, or only the
    /// labels' shaded surfaces.
    #[arg(long, default_value = "color", value_parser = variant::<LabelDisplay>(), requires = "labels")]
    pub label_display: LabelDisplay,
    /// Show only these labels (comma-separated values).
    #[arg(long, value_delimiter = ',', value_name = "LIST", requires = "labels")]
    pub show_labels: Vec<u32>,
    /// Hide these labels (comma-separated values).
    #[arg(long, value_delimiter = ',', value_name = "LIST", requires = "labels")]
    pub hide_labels: Vec<u32>,
    /// Instruction set of the render core (a set the CPU lacks is an error).
    #[arg(long, default_value = "auto", value_parser = variant::<Isa>())]
    pub isa: Isa,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Args)]
struct RenderArgs {
    #[command(flatten)]
    input: input::InputArgs,
    /// Output image: .png, or .jpg/.jpeg.
    #[arg(short, long)]
    output: PathBuf,
    #[command(flatten)]
    view: ViewArgs,
    /// Camera azimuth about the superior axis, degrees (90 = from the patient's left).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    azimuth: f64,
    /// Camera elevation, degrees (positive looks down).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    elevation: f64,
    /// Camera roll about the view direction, degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    roll: f64,
    /// Zoom: pixels per voxel, or `fit`.
    #[arg(long, default_value = "fit")]
    zoom: Zoom,
    /// Transparent-region skipping: none, bricks (TBR), octree (TBR+OPR), all (TBR+OPR+CIC).
    #[arg(long, default_value = "all", value_parser = variant::<Skip>())]
    skip: Skip,
    /// Gradient caching.
    #[arg(long, default_value = "brick", value_parser = variant::<GradientCache>())]
    gradient_cache: GradientCache,
    /// Early ray termination threshold on accumulated opacity.
    #[arg(long, default_value_t = 0.99, allow_hyphen_values = true)]
    ert: f32,
    /// Use the plain reference renderer (one thread, nothing skipped or cached).
    #[arg(long)]
    reference: bool,
    /// Render a turntable instead of one view: these azimuths (degrees, comma-separated), written as
    /// OUTPUT with `-NNN` before the extension.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    azimuths: Vec<f64>,
    /// Print a JSON report on stdout: setup time, each frame's times and file, peak resident memory.
    #[arg(long)]
    json: bool,
}

fn parse_number(v: &str, what: &str) -> Result<f64, String> {
    v.trim()
        .parse::<f64>()
        .map_err(|_| format!("`{v}` is not a number ({what})"))
}

fn parse_crop(s: &str) -> Result<Crop, String> {
    let (space, body) = match s.strip_prefix("vox:") {
        Some(b) => (CropSpace::Voxel, b),
        None => (CropSpace::Patient, s),
    };
    let axes: Vec<&str> = body.split(',').collect();
    if axes.len() != 3 {
        return Err(format!("`{s}` is not X0:X1,Y0:Y1,Z0:Z1 (three ranges)"));
    }
    let unit = if space == CropSpace::Voxel {
        "voxels"
    } else {
        "mm"
    };
    let (mut min, mut max) = ([0.0; 3], [0.0; 3]);
    for (i, a) in axes.iter().enumerate() {
        let (lo, hi) = a
            .split_once(':')
            .ok_or_else(|| format!("`{a}` is not LOW:HIGH"))?;
        min[i] = parse_number(lo, unit)?;
        max[i] = parse_number(hi, unit)?;
    }
    Ok(Crop { space, min, max })
}

fn parse_clip(s: &str) -> Result<ClipPlane, String> {
    let v: Vec<&str> = s.split(',').collect();
    if v.len() != 4 {
        return Err(format!("`{s}` is not NX,NY,NZ,D"));
    }
    let n = |i: usize| parse_number(v[i], "patient coordinates");
    Ok(ClipPlane {
        normal: [n(0)?, n(1)?, n(2)?],
        d: parse_number(v[3], "mm")?,
    })
}

/// `--gradient-opacity`'s points (one value holding a list, for clap).
#[derive(Clone, Debug)]
pub(crate) struct GradientPoints(pub Vec<[f64; 2]>);

fn parse_gradient_opacity(s: &str) -> Result<GradientPoints, String> {
    if s == "none" {
        return Ok(GradientPoints(Vec::new()));
    }
    s.split(',')
        .map(|p| {
            let (g, f) = p
                .split_once(':')
                .ok_or_else(|| format!("`{p}` is not G:F (magnitude:factor)"))?;
            Ok([
                parse_number(g, "data units per mm")?,
                parse_number(f, "an opacity factor")?,
            ])
        })
        .collect::<Result<_, String>>()
        .map(GradientPoints)
}

fn parse_eye(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<&str> = s.split(',').collect();
    if v.len() != 3 {
        return Err(format!("`{s}` is not X,Y,Z"));
    }
    let n = |i: usize| parse_number(v[i], "mm");
    Ok([n(0)?, n(1)?, n(2)?])
}

fn parse_window(s: &str) -> Result<Window, String> {
    let (l, w) = s
        .split_once(',')
        .ok_or_else(|| format!("`{s}` is not LEVEL,WIDTH"))?;
    let p = |v: &str| {
        v.trim()
            .parse::<f64>()
            .map_err(|_| format!("`{v}` is not a number (data units)"))
    };
    Ok(Window {
        level: p(l)?,
        width: p(w)?,
    })
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| format!("`{s}` is not WxH"))?;
    let p = |v: &str| {
        v.parse::<u32>()
            .map_err(|_| format!("`{v}` is not a size in pixels"))
    };
    Ok((p(w)?, p(h)?))
}

impl ViewArgs {
    pub(crate) fn transfer_function(&self) -> Result<TransferFunction> {
        if brickcast_render::tf::PRESETS.contains(&self.tf.as_str()) {
            return Ok(TransferFunction::preset(&self.tf)?);
        }
        let path = PathBuf::from(&self.tf);
        if !path.exists() {
            crate::usage!(
                "`{}` is neither a preset ({}) nor a file",
                self.tf,
                brickcast_render::tf::PRESETS.join(", ")
            );
        }
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        TransferFunction::from_json(&text).with_context(|| format!("in {}", path.display()))
    }

    /// The render request these options describe, with the default camera; validated.
    pub(crate) fn request(&self) -> Result<RenderRequest> {
        let tf = if brickcast_render::tf::PRESETS.contains(&self.tf.as_str())
            && self.gradient_opacity.is_none()
            && self.min_gradient.is_none()
        {
            TfSpec::Preset(self.tf.clone())
        } else {
            let mut tf = self.transfer_function()?;
            if let Some(g) = &self.gradient_opacity {
                tf.gradient_opacity = g.0.clone();
            }
            if let Some(m) = self.min_gradient {
                tf.shading.min_gradient = m;
            }
            tf.validate()
                .context("--gradient-opacity / --min-gradient")?;
            tf.into()
        };
        let req = RenderRequest {
            width: self.size.0,
            height: self.size.1,
            tf,
            step: self.step,
            gradient: self.gradient,
            shading: !self.no_shading,
            classification: self.classification,
            mode: self.mode,
            window: self.window,
            jitter: (!self.no_jitter).then_some(self.jitter),
            iso: self.iso,
            crop: self.crop,
            clip: self.clip.clone(),
            isa: self.isa,
            threads: self.threads,
            camera: Camera {
                projection: self.projection,
                fov: self.fov,
                eye: self.eye,
                ..Camera::default()
            },
            labels: self.label_style()?,
            ..Default::default()
        };
        req.validate()?;
        Ok(req)
    }

    /// The labels part of the request: the table file's entries, then `--show-labels` / `--hide-labels`.
    fn label_style(&self) -> Result<Option<Labels>> {
        if self.labels.is_none() {
            return Ok(None);
        }
        let mut table = match &self.label_colors {
            Some(p) => brickcast_render::labels::read_table(p)?,
            None => Vec::new(),
        };
        if !self.show_labels.is_empty() {
            // Only the labels named show, whatever the table says of the others.
            for e in &mut table {
                e.visible = false;
            }
        }
        let changes = self.show_labels.iter().map(|&v| (v, true));
        for (v, visible) in changes.chain(self.hide_labels.iter().map(|&v| (v, false))) {
            match table.iter_mut().find(|e| e.value == v) {
                Some(e) => e.visible = visible,
                None => table.push(LabelEntry {
                    visible,
                    ..LabelEntry::new(v)
                }),
            }
        }
        Ok(Some(Labels {
            display: self.label_display,
            table,
            hide_others: !self.show_labels.is_empty(),
        }))
    }

    /// The renderer of `vol`, with the label volume of `--labels` placed on it.
    pub(crate) fn renderer<'v>(
        &self,
        vol: &'v Volume,
        max_mib: u64,
    ) -> Result<Renderer<&'v Volume>> {
        let r = Renderer::new(vol);
        Ok(match &self.labels {
            Some(p) => {
                let t = std::time::Instant::now();
                let l = input::load_labels(p, vol, max_mib)?;
                let labelled = l.labels().skip(1).filter(|(_, n)| *n > 0).count();
                eprintln!(
                    "labels: {labelled} labels on the scan's grid ({:.2} s, {} MiB)",
                    t.elapsed().as_secs_f64(),
                    l.bytes() >> 20
                );
                r.with_labels(std::sync::Arc::new(l))?
            }
            None => r,
        })
    }
}

fn render(a: RenderArgs) -> Result<()> {
    let base = a.view.request()?;
    let mut req = RenderRequest {
        camera: Camera {
            azimuth: a.azimuth,
            elevation: a.elevation,
            roll: a.roll,
            zoom: a.zoom,
            ..base.camera
        },
        skip: a.skip,
        gradient_cache: a.gradient_cache,
        ert: a.ert,
        reference: a.reference,
        ..base
    };
    req.validate()?;
    // Refused before the scan is loaded: an output name whose extension names no image format we write.
    image_out::format_of(&a.output)?;
    let t_setup = std::time::Instant::now();
    let (vol, _) = a.input.load()?;
    let load_s = t_setup.elapsed().as_secs_f64();
    let r = a.view.renderer(&vol, a.input.max_mib)?;
    let (tf, classification) = req.classification_tf()?;
    if let Some(w) = brickcast_render::tf::transparency_warning(&tf, &vol) {
        eprintln!("brickcast: warning: {w}");
    }
    r.prepare(&tf, classification, req.step)?;
    let setup_s = t_setup.elapsed().as_secs_f64();
    if !a.azimuths.is_empty() || a.json {
        let azimuths = if a.azimuths.is_empty() {
            vec![a.azimuth]
        } else {
            a.azimuths.clone()
        };
        let mut frames = Vec::new();
        for (i, &az) in azimuths.iter().enumerate() {
            req.camera.azimuth = az;
            let t = std::time::Instant::now();
            let frame = r.render(&req)?;
            let frame_s = t.elapsed().as_secs_f64();
            let path = if a.azimuths.is_empty() {
                a.output.clone()
            } else {
                numbered(&a.output, i)
            };
            image_out::write(&path, &frame.image)?;
            frames.push(serde_json::json!({
                "azimuth": az, "file": path, "frame_s": frame_s,
                "prerender_s": frame.counters.prerender_s, "render_s": frame.counters.render_s,
                "isa": frame.isa, "counters": frame.counters,
            }));
        }
        let report = serde_json::json!({
            "input": a.input.input, "dims": vol.dims(), "load_s": load_s, "setup_s": setup_s,
            "request": req, "frames": frames, "peak_rss_bytes": brickcast_report::peak_rss_bytes(),
        });
        if a.json {
            outln!("{}", serde_json::to_string_pretty(&report)?);
        }
        return Ok(());
    }
    let frame = r.render(&req)?;
    image_out::write(&a.output, &frame.image)?;
    if std::env::var_os("BRICKCAST_COUNTERS").is_some() {
        eprintln!("{:#?}", frame.counters);
    }
    let c = frame.counters;
    eprintln!(
        "wrote {} ({}x{}, zoom {:.3} px/voxel, {}): pre-render {:.1} ms, render {:.1} ms, {} samples, {} visible",
        a.output.display(),
        req.width,
        req.height,
        frame.zoom,
        frame.isa.name(),
        c.prerender_s * 1e3,
        c.render_s * 1e3,
        c.samples_taken,
        c.samples_visible
    );
    Ok(())
}

/// `out.png` → `out-007.png`.
fn numbered(p: &std::path::Path, i: usize) -> PathBuf {
    let stem = p
        .file_stem()
        .map(|s| s.to_string_lossy())
        .unwrap_or_default();
    let ext = p
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    p.with_file_name(format!("{stem}-{i:03}{ext}"))
}

fn info(a: InfoArgs) -> Result<()> {
    let t = std::time::Instant::now();
    let (vol, report) = a.input.load()?;
    let load_s = t.elapsed().as_secs_f64();
    let peak = brickcast_report::peak_rss_bytes();
    let t = std::time::Instant::now();
    let r = Renderer::new(&vol);
    let preprocess_s = t.elapsed().as_secs_f64();
    let accel = brickcast_report::worst_case_accel(&r);
    let mut out = brickcast_report::Info::new(&vol, &report, load_s, preprocess_s, &accel)
        .with_peak_memory(peak);
    out.input = a.input.input.clone();
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        input::print_info(&out);
    }
    Ok(())
}

fn convert(a: ConvertArgs) -> Result<()> {
    let (vol, _) = a.input.load()?;
    let t = std::time::Instant::now();
    let ty = brickcast_formats::write(&vol, &a.output)?;
    eprintln!(
        "wrote {} ({:?} voxels as {ty:?}, {:.2} s)",
        a.output.display(),
        vol.dims(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

fn view(a: ViewCmd) -> Result<()> {
    let root = a
        .root
        .as_deref()
        .map(|r| {
            brickcast_viewer::root::Root::new(r).with_context(|| format!("--root {}", r.display()))
        })
        .transpose()?;
    let (vol, report) = a.input.load()?;
    // What the page shows: the last two path components (a series folder is often called `dicom`).
    let name = if a.input.input.starts_with("demo") {
        a.input.input.clone()
    } else {
        let p = std::path::Path::new(&a.input.input);
        let parts: Vec<String> = p
            .components()
            .filter(|c| matches!(c, std::path::Component::Normal(_)))
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect();
        parts[parts.len().saturating_sub(2)..].join("/")
    };
    let mut loaded = brickcast_viewer::Loaded::new(vol, &report, &name);
    if let Some(p) = &a.labels {
        let table = match &a.label_colors {
            Some(t) => brickcast_render::labels::read_table(t)?,
            None => Vec::new(),
        };
        let l = input::load_labels(p, &loaded.volume, a.input.max_mib)?;
        let file = p.file_name().unwrap_or_default().to_string_lossy();
        loaded = loaded.with_labels(l, &file, &table);
    }
    let hosts = a
        .allow_hosts
        .iter()
        .fold(brickcast_viewer::hosts::Hosts::loopback(), |h, n| {
            h.allow(n)
        });
    let state = brickcast_viewer::AppState::with_hosts(loaded, root, a.input.options()?, hosts);
    let addr = std::net::SocketAddr::new(a.host, a.port);
    brickcast_viewer::run_blocking(addr, state, |bound| {
        if !bound.ip().is_loopback() {
            eprintln!("brickcast: warning: listening on {bound}, reachable from other machines");
        }
        // Not `outln!`: a closed stdout must not stop the server.
        use std::io::Write as _;
        let _ = writeln!(
            std::io::stdout(),
            "brickcast viewer: http://{bound}/  (Ctrl-C to stop)"
        );
    })
    .with_context(|| format!("serving on {addr}"))
}

/// Ends the program after a failed write to stdout: quietly (exit 0) when the reader went away, as `head`
/// makes it; with an error (exit 1) otherwise.
pub(crate) fn stdout_failed(e: std::io::Error) -> ! {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        std::process::exit(0);
    }
    eprintln!("brickcast: error: writing to stdout: {e}");
    std::process::exit(1);
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let res = match cli.command {
        Command::Render(a) => render(a),
        Command::Info(a) => info(a),
        Command::Bench(a) => bench::run(a),
        Command::View(a) => view(a),
        Command::Convert(a) => convert(a),
        Command::Tf(a) => {
            let v = ViewArgs {
                size: (1, 1),
                tf: a.name,
                step: 1.0,
                gradient: GradientFilter::Neumann,
                no_shading: false,
                classification: ClassifyMode::Post,
                mode: BlendMode::Composite,
                window: None,
                jitter: 0,
                no_jitter: false,
                iso: None,
                crop: None,
                clip: Vec::new(),
                gradient_opacity: None,
                min_gradient: None,
                projection: Projection::Orthographic,
                fov: brickcast_render::camera::DEFAULT_FOV,
                eye: None,
                labels: None,
                label_colors: None,
                label_display: LabelDisplay::Color,
                show_labels: Vec::new(),
                hide_labels: Vec::new(),
                isa: Isa::Auto,
                threads: None,
            };
            v.transfer_function().map(|tf| outln!("{}", tf.to_json()))
        }
    };
    match res {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("brickcast: error: {e:#}");
            ExitCode::from(exit_code(&e))
        }
    }
}

/// The exit code of a failed command (README, "Exit codes"): 3 the input could not be read; 2 the command line
/// asks for something invalid (clap's own usage errors exit 2 as well); 1 anything else (rendering, writing).
fn exit_code(e: &anyhow::Error) -> u8 {
    use brickcast_render::{tf::TfError, RenderError, RequestError};
    if e.chain().any(|c| {
        c.downcast_ref::<brickcast_formats::FormatError>().is_some()
            || c.is::<brickcast_render::LabelError>()
    }) {
        3
    } else if e.chain().any(|c| {
        c.is::<UsageError>()
            || c.is::<RequestError>()
            || c.is::<TfError>()
            || matches!(
                c.downcast_ref::<RenderError>(),
                Some(RenderError::Request(_))
            )
    }) {
        2
    } else {
        1
    }
}

/// A command-line value that is refused (exit code 2).
#[derive(Debug)]
pub(crate) struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

/// `Err(UsageError)` with a formatted message.
macro_rules! usage {
    ($($t:tt)*) => { return Err($crate::UsageError(format!($($t)*)).into()) };
}
pub(crate) use usage;
