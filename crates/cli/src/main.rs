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
    Camera, GradientCache, GradientFilter, Isa, RenderRequest, Renderer, Skip, TfSpec,
    TransferFunction, Variants, Zoom,
};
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
        let tf = if brickcast_render::tf::PRESETS.contains(&self.tf.as_str()) {
            TfSpec::Preset(self.tf.clone())
        } else {
            self.transfer_function()?.into()
        };
        let req = RenderRequest {
            width: self.size.0,
            height: self.size.1,
            tf,
            step: self.step,
            gradient: self.gradient,
            shading: !self.no_shading,
            classification: self.classification,
            isa: self.isa,
            threads: self.threads,
            ..Default::default()
        };
        req.validate()?;
        Ok(req)
    }
}

fn render(a: RenderArgs) -> Result<()> {
    let mut req = RenderRequest {
        camera: Camera {
            azimuth: a.azimuth,
            elevation: a.elevation,
            roll: a.roll,
            zoom: a.zoom,
            ..Camera::default()
        },
        skip: a.skip,
        gradient_cache: a.gradient_cache,
        ert: a.ert,
        reference: a.reference,
        ..a.view.request()?
    };
    req.validate()?;
    // Refused before the scan is loaded: an output name whose extension names no image format we write.
    image_out::format_of(&a.output)?;
    let t_setup = std::time::Instant::now();
    let (vol, _) = a.input.load()?;
    let load_s = t_setup.elapsed().as_secs_f64();
    let r = Renderer::new(&vol);
    let tf = req.tf.resolve()?;
    if let Some(w) = brickcast_render::tf::transparency_warning(&tf, &vol) {
        eprintln!("brickcast: warning: {w}");
    }
    r.prepare(&tf, req.classification, req.step)?;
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
    let loaded = brickcast_viewer::Loaded::new(vol, &report, &name);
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
    if e.chain()
        .any(|c| c.downcast_ref::<brickcast_formats::FormatError>().is_some())
    {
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
