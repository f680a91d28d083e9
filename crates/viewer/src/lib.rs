//! brickcast's interactive viewer: a local HTTP + WebSocket server that renders a scan with the paper's
//! ray caster and streams the frames to a page in the browser (the paper's post-rendering step, "sent over
//! the network to a client").
//!
//! - `GET /` serves the page (HTML, CSS and JavaScript embedded in the binary; nothing from a CDN).
//! - `GET /ws` opens the WebSocket of [`protocol`]: views, transfer functions, settings, folder listings and
//!   `open` requests in; frames, histogram, progress and errors out.
//!
//! Each connection has its own renderer (classification, CIC) over a shared, immutable volume; a scan opened
//! by two tabs is loaded once.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod hosts;
pub mod image;
mod pacing;
pub mod protocol;
pub mod root;
mod session;

use axum::extract::{State, WebSocketUpgrade};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use brickcast_formats::{FormatError, LoadReport, ReadOptions};
use brickcast_volume::Volume;
use protocol::{Histogram, VolumeInfo};
use root::Root;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, Weak};

pub use session::{default_tf, INTERACTIVE_TARGET_S};

/// A loaded scan with what the page shows of it.
pub struct Loaded {
    /// The voxels.
    pub volume: Arc<Volume>,
    /// Its description.
    pub info: VolumeInfo,
    /// Its histogram.
    pub histogram: Histogram,
    /// Its pre-processing (per-brick statistics), shared by every connection's renderer.
    pub stats: Arc<brickcast_accel::BrickStats>,
    /// A label volume placed on it, and its list for the page.
    pub labels: Option<(Arc<brickcast_render::LabelVolume>, protocol::LabelsInfo)>,
}

impl Loaded {
    /// Describes a loaded volume; `name` is what the page shows as its name.
    pub fn new(volume: Volume, report: &LoadReport, name: &str) -> Self {
        let stats = Arc::new(brickcast_accel::BrickStats::build(volume.bricks()));
        Self::shared(Arc::new(volume), stats, report, name)
    }

    /// [`Loaded::new`] of a volume held elsewhere too (the Python package's), with its pre-processing.
    ///
    /// # Panics
    /// When `stats` are of another volume.
    pub fn shared(
        volume: Arc<Volume>,
        stats: Arc<brickcast_accel::BrickStats>,
        report: &LoadReport,
        name: &str,
    ) -> Self {
        assert_eq!(stats.brick_count(), volume.bricks().brick_count());
        let (lo, hi) = volume.value_range();
        let info = VolumeInfo {
            name: name.into(),
            format: report.format.clone(),
            transfer_syntax: report.transfer_syntax.as_ref().map(|t| t.name.clone()),
            dims: volume.dims(),
            spacing: volume.spacing(),
            world_from_voxel: volume.world_from_voxel().m,
            modality: volume.metadata.modality.clone(),
            description: volume.metadata.description.clone(),
            value_range: [lo, hi],
            bytes: volume.storage_bytes(),
            warnings: report.warnings.clone(),
        };
        let histogram = image::histogram(&volume);
        Self {
            stats,
            volume,
            info,
            histogram,
            labels: None,
        }
    }

    /// The scan with a label volume placed on it ([`brickcast_render::LabelVolume::place`]): every connection
    /// starts with it; `name` is the label file's, `table` gives the page names and colours.
    pub fn with_labels(
        mut self,
        labels: brickcast_render::LabelVolume,
        name: &str,
        table: &[brickcast_render::LabelEntry],
    ) -> Self {
        let info = protocol::LabelsInfo::new(name, &labels, table);
        self.labels = Some((Arc::new(labels), info));
        self
    }
}

/// What every connection shares.
pub struct AppState {
    /// Where `open` may read from (None: opening is disabled).
    pub root: Option<Root>,
    /// The scan a new connection starts with.
    pub initial: Arc<Loaded>,
    /// Reader options for `open`.
    pub read_options: ReadOptions,
    /// Which `Host` and `Origin` headers may open the WebSocket.
    pub hosts: hosts::Hosts,
    /// Frames rendering at once, across connections (as many as cores; fair, first come first served).
    pub render_slots: Arc<tokio::sync::Semaphore>,
    /// The lane of each connection's first frame (one at a time, besides `render_slots`).
    pub first_frame_slots: Arc<tokio::sync::Semaphore>,
    /// Open WebSocket connections.
    connections: Arc<std::sync::atomic::AtomicUsize>,
    cache: Mutex<HashMap<String, Weak<Loaded>>>,
}

impl AppState {
    /// The shared state of a server that starts every connection on `initial`, answering loopback names and
    /// IP addresses ([`hosts::Hosts::loopback`]).
    pub fn new(initial: Loaded, root: Option<Root>, read_options: ReadOptions) -> Arc<Self> {
        Self::with_hosts(initial, root, read_options, hosts::Hosts::loopback())
    }

    /// [`AppState::new`] answering the host names of `hosts`.
    pub fn with_hosts(
        initial: Loaded,
        root: Option<Root>,
        read_options: ReadOptions,
        hosts: hosts::Hosts,
    ) -> Arc<Self> {
        Arc::new(Self {
            root,
            initial: Arc::new(initial),
            read_options,
            hosts,
            render_slots: Arc::new(tokio::sync::Semaphore::new(
                std::thread::available_parallelism().map_or(2, |n| n.get()),
            )),
            first_frame_slots: Arc::new(tokio::sync::Semaphore::new(1)),
            connections: Default::default(),
            cache: Mutex::new(HashMap::new()),
        })
    }

    /// WebSocket connections open now.
    pub fn connections(&self) -> usize {
        self.connections.load(std::sync::atomic::Ordering::Acquire)
    }

    fn cached(&self, input: &str) -> Option<Arc<Loaded>> {
        self.cache
            .lock()
            .expect("cache")
            .get(input)
            .and_then(Weak::upgrade)
    }

    /// Reads a file under the root (as the page may see its errors: paths relative to the root).
    fn read(
        &self,
        input: &str,
        progress: brickcast_formats::Progress<'_>,
    ) -> Result<(Volume, LoadReport), String> {
        // Detached data files must lie under the root, as the headers naming them do.
        let opts = ReadOptions {
            data_root: self.root.as_ref().map(|r| r.dir().to_path_buf()),
            ..self.read_options.clone()
        };
        brickcast_formats::load(input, &opts, progress).map_err(|e: FormatError| {
            // The full chain: which file, which field, and the cause.
            let s = e.chain();
            // Only paths relative to the root reach the page.
            match &self.root {
                Some(root) => root.redact(&s),
                None => s,
            }
        })
    }

    /// Reads the segmentation `input` and places it on `scan`.
    fn load_labels(
        &self,
        input: &str,
        scan: &Volume,
        progress: brickcast_formats::Progress<'_>,
    ) -> Result<brickcast_render::LabelVolume, String> {
        let (labels, _) = self.read(input, progress)?;
        brickcast_render::LabelVolume::place(scan, &labels).map_err(|e| e.to_string())
    }

    fn load(
        &self,
        input: &str,
        name: &str,
        progress: brickcast_formats::Progress<'_>,
    ) -> Result<Arc<Loaded>, String> {
        let (vol, report) = self.read(input, progress)?;
        let mut report = report;
        if let Some(root) = &self.root {
            for w in &mut report.warnings {
                *w = root.redact(w);
            }
        }
        let l = Arc::new(Loaded::new(vol, &report, name));
        let mut cache = self.cache.lock().expect("cache");
        cache.retain(|_, w| w.strong_count() > 0);
        cache.insert(input.to_string(), Arc::downgrade(&l));
        Ok(l)
    }
}

const INDEX_HTML: &str = include_str!("../web/index.html");
const APP_JS: &str = include_str!("../web/app.js");
const STYLE_CSS: &str = include_str!("../web/style.css");

fn asset(body: &'static str, mime: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, mime),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

async fn ws(
    headers: HeaderMap,
    State(state): State<Arc<AppState>>,
    upgrade: WebSocketUpgrade,
) -> Response {
    // Refused before the upgrade: a page of another web site, or a rebinding DNS name (see `hosts`).
    if let Err(why) = state.hosts.check(&headers) {
        return (StatusCode::FORBIDDEN, format!("forbidden: {why}\n")).into_response();
    }
    // Each connection holds a renderer and its caches: their number is bounded.
    let Some(guard) = ConnectionGuard::take(&state.connections) else {
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            format!("too many connections (at most {MAX_CONNECTIONS})\n"),
        )
            .into_response();
    };
    upgrade
        .max_message_size(protocol::HARD_MESSAGE_BYTES)
        .max_frame_size(protocol::HARD_MESSAGE_BYTES)
        .on_upgrade(move |socket| async move {
            session::run(socket, state).await;
            drop(guard);
        })
}

/// Most WebSocket connections served at once; more are answered 503.
pub const MAX_CONNECTIONS: usize = 64;

/// One counted connection; the count drops with it.
struct ConnectionGuard(Arc<std::sync::atomic::AtomicUsize>);

impl ConnectionGuard {
    fn take(count: &Arc<std::sync::atomic::AtomicUsize>) -> Option<Self> {
        use std::sync::atomic::Ordering;
        count
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (n < MAX_CONNECTIONS).then_some(n + 1)
            })
            .ok()
            .map(|_| Self(count.clone()))
    }
}

impl Drop for ConnectionGuard {
    fn drop(&mut self) {
        self.0.fetch_sub(1, std::sync::atomic::Ordering::AcqRel);
    }
}

/// The routes: the page, its script and style, and the WebSocket.
pub fn router(state: Arc<AppState>) -> Router {
    Router::new()
        .route(
            "/",
            get(|| async { asset(INDEX_HTML, "text/html; charset=utf-8") }),
        )
        .route(
            "/app.js",
            get(|| async { asset(APP_JS, "text/javascript; charset=utf-8") }),
        )
        .route(
            "/style.css",
            get(|| async { asset(STYLE_CSS, "text/css; charset=utf-8") }),
        )
        .route("/ws", get(ws))
        // Browsers ask for an icon; there is none.
        .route("/favicon.ico", get(|| async { StatusCode::NO_CONTENT }))
        .with_state(state)
}

/// Serves on `listener` until the process ends.
pub async fn serve(listener: tokio::net::TcpListener, state: Arc<AppState>) -> std::io::Result<()> {
    axum::serve(listener, router(state)).await
}

/// Runs a server on its own runtime: binds `addr`, calls `on_bound` with the bound address, serves forever.
pub fn run_blocking(
    addr: std::net::SocketAddr,
    state: Arc<AppState>,
    on_bound: impl FnOnce(std::net::SocketAddr),
) -> std::io::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        // Rendering runs on rayon's pool; the runtime only moves messages.
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(addr).await?;
        on_bound(listener.local_addr()?);
        serve(listener, state).await
    })
}

/// Starts a server on a background thread (for tests and benchmarks); returns the bound address.
pub fn spawn(
    addr: std::net::SocketAddr,
    state: Arc<AppState>,
) -> std::io::Result<std::net::SocketAddr> {
    let (tx, rx) = std::sync::mpsc::channel();
    let err_tx = tx.clone();
    std::thread::Builder::new()
        .name("brickcast-viewer".into())
        .spawn(move || {
            if let Err(e) = run_blocking(addr, state, |a| {
                let _ = tx.send(Ok(a));
            }) {
                let _ = err_tx.send(Err(e));
            }
        })?;
    rx.recv()
        .map_err(|_| std::io::Error::other("server thread ended before binding"))?
}
