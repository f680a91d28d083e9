//! One WebSocket connection: a reader that validates messages, a writer, and a render loop in which the
//! newest view always wins.
//!
//! # Invariants
//! - At most one render per connection is in flight; requests that arrive meanwhile overwrite one
//!   pending slot, so the server never queues frames behind the user.
//! - Frames go through a bounded channel to the writer: a slow client slows its own render loop, never
//!   the server's memory.
//! - Rendering runs on blocking threads (and the rayon pool), never on the async runtime's workers, one
//!   frame per render slot ([`crate::AppState`]'s semaphore, first come first served, as many as cores); a
//!   connection's first frame takes a separate slot (one), so a new tab waits only behind other new tabs.
//! - A client that does not take a message within [`SEND_TIMEOUT_S`] is disconnected.

use crate::image;
use crate::pacing::Pacing;
use crate::protocol::{ClientMsg, FrameHeader, LabelsInfo, ServerMsg, ViewReq};
use crate::{AppState, Loaded};
use axum::extract::ws::{Message, WebSocket};
use brickcast_render::{Camera, LabelVolume, RenderRequest, Renderer, TransferFunction, Zoom};
use futures_util::{SinkExt, StreamExt};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, Notify};

/// Render time aimed at for a frame while the user interacts, seconds: with encoding and sending, about 21
/// frames a second (the viewer's aim is at least 20 while dragging, at the largest image that allows).
pub const INTERACTIVE_TARGET_S: f64 = 0.045;
/// Smallest fraction of the image edge rendered while interacting.
pub const MIN_INTERACTIVE_SCALE: f64 = 0.25;
/// Largest step used while interacting, voxels.
pub const MAX_INTERACTIVE_STEP: f32 = 2.0;
/// Messages a client may send per second on average.
pub const RATE_PER_S: f64 = 120.0;
/// Burst of messages allowed above the average.
pub const RATE_BURST: f64 = 240.0;
/// Longest a message to the client may wait to be sent, seconds: a client that stops reading is closed, and
/// its renderer, caches and frames are freed.
pub const SEND_TIMEOUT_S: f64 = 10.0;

#[derive(Default)]
struct Pending {
    view: Option<ViewReq>,
    tf: Option<TransferFunction>,
    /// Settings messages in order (each sets some fields of the request).
    settings: Vec<serde_json::Map<String, serde_json::Value>>,
    open: Option<String>,
    labels: Option<String>,
    closed: bool,
}

impl Pending {
    fn any(&self) -> bool {
        self.view.is_some()
            || self.tf.is_some()
            || !self.settings.is_empty()
            || self.open.is_some()
            || self.labels.is_some()
    }
}

struct Shared {
    pending: Mutex<Pending>,
    notify: Notify,
    /// Signalled once when the client has gone (a render loop waiting for a slot gives up).
    gone: Notify,
}

/// Token bucket over incoming messages.
struct Rate {
    tokens: f64,
    last: Instant,
}

impl Rate {
    fn allow(&mut self) -> bool {
        let now = Instant::now();
        self.tokens = (self.tokens + now.duration_since(self.last).as_secs_f64() * RATE_PER_S)
            .min(RATE_BURST);
        self.last = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

fn text(m: &ServerMsg) -> Message {
    Message::Text(
        serde_json::to_string(m)
            .expect("server messages serialize")
            .into(),
    )
}

fn error(message: impl Into<String>) -> Message {
    text(&ServerMsg::Error {
        message: message.into(),
    })
}

/// Serves one connection until the client goes away.
pub async fn run(socket: WebSocket, state: Arc<AppState>) {
    let (mut sink, mut stream) = socket.split();
    let (tx, mut rx) = mpsc::channel::<Message>(4);
    let writer = tokio::spawn(async move {
        let timeout = Duration::from_secs_f64(SEND_TIMEOUT_S);
        while let Some(m) = rx.recv().await {
            // A client that stopped reading ends here: the channel closes, and with it the render loop.
            match tokio::time::timeout(timeout, sink.send(m)).await {
                Ok(Ok(())) => {}
                _ => break,
            }
        }
        drop(rx);
        let _ = tokio::time::timeout(Duration::from_secs(1), sink.close()).await;
    });
    let shared = Arc::new(Shared {
        pending: Mutex::new(Pending::default()),
        notify: Notify::new(),
        gone: Notify::new(),
    });
    let render = tokio::spawn(render_loop(state.clone(), shared.clone(), tx.clone()));
    let mut rate = Rate {
        tokens: RATE_BURST,
        last: Instant::now(),
    };
    let mut last_rate_error = Instant::now() - Duration::from_secs(10);
    loop {
        let msg = tokio::select! {
            m = stream.next() => m,
            // The writer gave up on this client: stop reading it too.
            _ = tx.closed() => None,
        };
        let Some(Ok(msg)) = msg else { break };
        let body = match msg {
            Message::Text(t) => t,
            Message::Binary(_) => {
                let _ = tx.send(error("binary messages are not accepted")).await;
                continue;
            }
            Message::Close(_) => break,
            _ => continue,
        };
        if !rate.allow() {
            // One error reply per second at most; the message itself is dropped.
            if last_rate_error.elapsed() >= Duration::from_secs(1) {
                last_rate_error = Instant::now();
                let _ = tx
                    .send(error(format!(
                        "too many messages: over {RATE_PER_S} per second"
                    )))
                    .await;
            }
            continue;
        }
        let m = match ClientMsg::parse(body.as_str()) {
            Ok(m) => m,
            Err(e) => {
                let _ = tx.send(error(e.to_string())).await;
                continue;
            }
        };
        match m {
            ClientMsg::List { dir } => {
                let st = state.clone();
                let reply = tokio::task::spawn_blocking(move || match &st.root {
                    None => error(crate::root::RootError::NoRoot.to_string()),
                    Some(root) => match root.list(&dir) {
                        Ok(entries) => text(&ServerMsg::Listing { dir, entries }),
                        Err(e) => error(e.to_string()),
                    },
                })
                .await
                .unwrap_or_else(|_| error("listing failed"));
                let _ = tx.send(reply).await;
            }
            other => {
                let mut p = shared.pending.lock().expect("pending");
                match other {
                    ClientMsg::View(v) => p.view = Some(v),
                    ClientMsg::Tf { tf } => p.tf = Some(tf),
                    ClientMsg::Settings { request } => {
                        // Bounded: a client that floods settings keeps only the latest few.
                        if p.settings.len() >= 16 {
                            p.settings.remove(0);
                        }
                        p.settings.push(request)
                    }
                    ClientMsg::Open { path } => {
                        // Labels asked for before belong to the scan being replaced.
                        p.labels = None;
                        p.open = Some(path)
                    }
                    ClientMsg::Labels { path } => p.labels = Some(path),
                    ClientMsg::List { .. } => unreachable!("handled above"),
                }
                drop(p);
                shared.notify.notify_one();
            }
        }
    }
    shared.pending.lock().expect("pending").closed = true;
    shared.notify.notify_one();
    shared.gone.notify_one();
    drop(tx);
    // The render loop ends after the frame in flight (if any); the writer when every sender is gone.
    let _ = render.await;
    let _ = writer.await;
}

/// The default transfer function for a scan: `mr-default` for MR and other non-negative data, else `ct-bone`.
pub fn default_tf(loaded: &Loaded) -> TransferFunction {
    let mr = loaded.info.modality.as_deref() == Some("MR")
        || (loaded.info.modality.as_deref() != Some("CT") && loaded.info.value_range[0] >= 0.0);
    TransferFunction::preset(if mr { "mr-default" } else { "ct-bone" }).expect("preset exists")
}

/// A connection's renderer over a loaded scan, on the scan's shared pre-processing, with its label volume.
fn renderer_of(loaded: &Loaded, labels: Option<&Arc<LabelVolume>>) -> Renderer {
    let r = Renderer::with_stats(loaded.volume.clone(), loaded.stats.clone())
        .unwrap_or_else(|| Renderer::new(loaded.volume.clone()));
    match labels {
        // Placed on this scan's grid: the dimensions agree.
        Some(l) => r.with_labels(l.clone()).unwrap_or_else(|_| {
            Renderer::with_stats(loaded.volume.clone(), loaded.stats.clone())
                .unwrap_or_else(|| Renderer::new(loaded.volume.clone()))
        }),
        None => r,
    }
}

struct RenderState {
    loaded: Arc<Loaded>,
    renderer: Renderer,
    /// The label volume on the scan, if any, and its list.
    labels: Option<(Arc<LabelVolume>, LabelsInfo)>,
    /// The session's render request: transfer function and settings (camera and size come with each view).
    request: RenderRequest,
    tf: TransferFunction,
    /// Render times of recent interactive frames by size.
    pacing: Pacing,
    /// The transfer function last checked for showing nothing, and the warning it got.
    tf_checked: Option<(TransferFunction, Option<String>)>,
}

/// The image edge fraction and step of a frame.
fn frame_plan(rs: &RenderState, v: &ViewReq) -> (f64, f32) {
    let step = rs.request.step;
    if !v.interactive {
        return (1.0, step);
    }
    let step = (step * 2.0).min(MAX_INTERACTIVE_STEP).max(step);
    // Sixteenths of the edge, so that the page sees few distinct sizes (and each is a small step from the
    // next, which the pacing can try): the largest predicted to render in time.
    let scales: Vec<f64> = ((MIN_INTERACTIVE_SCALE * 16.0).ceil() as usize..=16)
        .map(|e| e as f64 / 16.0)
        .collect();
    let pixels: Vec<f64> = scales
        .iter()
        .map(|&s| {
            let (w, h) = frame_size(v, s);
            w as f64 * h as f64
        })
        .collect();
    let scale = match rs.pacing.choose(&pixels, INTERACTIVE_TARGET_S) {
        Some(i) => scales[i],
        None => 0.5,
    };
    (scale, step)
}

/// The image size of a frame at `scale` of the view's edge.
fn frame_size(v: &ViewReq, scale: f64) -> (u32, u32) {
    (
        ((v.width as f64 * scale).round() as u32).max(1),
        ((v.height as f64 * scale).round() as u32).max(1),
    )
}

/// Renders and encodes one frame (on a blocking thread).
fn render_frame(rs: &mut RenderState, v: &ViewReq) -> Result<Vec<u8>, String> {
    let t = Instant::now();
    let (scale, step) = frame_plan(rs, v);
    let (w, h) = frame_size(v, scale);
    let camera = Camera {
        zoom: match v.camera.zoom {
            Zoom::Factor(z) => Zoom::Factor(z * w as f64 / v.width as f64),
            Zoom::Fit => Zoom::Fit,
        },
        pan: [
            v.camera.pan[0] * w as f64 / v.width as f64,
            v.camera.pan[1] * h as f64 / v.height as f64,
        ],
        ..v.camera
    };
    let req = RenderRequest {
        width: w,
        height: h,
        camera,
        step,
        // Jitter is for still frames: while the view moves, its noise would only flicker.
        jitter: if v.interactive {
            None
        } else {
            rs.request.jitter
        },
        ..rs.request.clone()
    };
    let frame = rs.renderer.render(&req).map_err(|e| e.to_string())?;
    let render_s = t.elapsed().as_secs_f64();
    if v.interactive {
        rs.pacing
            .record(w as f64 * h as f64, frame.counters.render_s.max(1e-6));
    }
    if rs.tf_checked.as_ref().is_none_or(|(tf, _)| *tf != rs.tf) {
        let w = brickcast_render::tf::transparency_warning(&rs.tf, &rs.loaded.volume);
        rs.tf_checked = Some((rs.tf.clone(), w));
    }
    let mut warnings = rs.loaded.info.warnings.clone();
    warnings.extend(rs.tf_checked.as_ref().and_then(|(_, w)| w.clone()));
    let te = Instant::now();
    let (w, h) = (w as usize, h as usize);
    let rgb = frame.image.to_rgb8();
    let (bytes, format) = if v.interactive {
        (image::jpeg(&rgb, w, h), "jpeg")
    } else {
        (image::png(&rgb, w, h), "png")
    };
    let header = FrameHeader {
        id: v.id,
        width: w,
        height: h,
        display_width: v.width as usize,
        display_height: v.height as usize,
        format: format.into(),
        interactive: v.interactive,
        step,
        zoom: frame.zoom * v.width as f64 / w as f64,
        eye: frame.eye,
        render_ms: render_s * 1e3,
        encode_ms: te.elapsed().as_secs_f64() * 1e3,
        isa: frame.isa.name().into(),
        warnings,
        counters: frame.counters,
    };
    Ok(header.pack(&bytes))
}

fn labels_msg(info: &LabelsInfo) -> Message {
    text(&ServerMsg::Labels { info: info.clone() })
}

fn volume_msg(rs: &RenderState) -> Message {
    text(&ServerMsg::Volume {
        info: Box::new(rs.loaded.info.clone()),
        histogram: rs.loaded.histogram.clone(),
        tf: rs.tf.clone(),
    })
}

async fn render_loop(state: Arc<AppState>, shared: Arc<Shared>, tx: mpsc::Sender<Message>) {
    let loaded = state.initial.clone();
    let tf = default_tf(&loaded);
    let request = RenderRequest {
        tf: tf.clone().into(),
        ..RenderRequest::default()
    };
    let hello = ServerMsg::Hello {
        presets: brickcast_render::tf::PRESETS
            .iter()
            .map(|p| TransferFunction::preset(p).expect("preset exists"))
            .collect(),
        tf: tf.clone(),
        request: Box::new(request.clone()),
        isas: std::iter::once(brickcast_render::Isa::Auto)
            .chain(brickcast_render::Isa::CONCRETE)
            .filter(|i| i.available())
            .map(|i| i.name())
            .collect(),
        can_open: state.root.is_some(),
    };
    if tx.send(text(&hello)).await.is_err() {
        return;
    }
    let Ok(renderer) = tokio::task::spawn_blocking({
        let l = loaded.clone();
        move || renderer_of(&l, l.labels.as_ref().map(|(v, _)| v))
    })
    .await
    else {
        return;
    };
    let mut rs = RenderState {
        labels: loaded.labels.clone(),
        loaded,
        renderer,
        request,
        tf,
        pacing: Pacing::default(),
        tf_checked: None,
    };
    if tx.send(volume_msg(&rs)).await.is_err() {
        return;
    }
    if let Some((_, info)) = &rs.labels {
        if tx.send(labels_msg(info)).await.is_err() {
            return;
        }
    }
    let mut first_frame = true;
    loop {
        // Wait for work; whatever arrived meanwhile is taken at once (latest wins).
        let p = loop {
            {
                let mut p = shared.pending.lock().expect("pending");
                if p.closed {
                    return;
                }
                if p.any() {
                    break std::mem::take(&mut *p);
                }
            }
            shared.notify.notified().await;
        };
        if let Some(path) = p.open {
            match open(&state, &path, &tx).await {
                Ok(loaded) => {
                    let Ok(renderer) = tokio::task::spawn_blocking({
                        let l = loaded.clone();
                        move || renderer_of(&l, l.labels.as_ref().map(|(v, _)| v))
                    })
                    .await
                    else {
                        return;
                    };
                    rs.tf = default_tf(&loaded);
                    rs.request.tf = rs.tf.clone().into();
                    // Another scan: the labels of the last are gone (the scan's own, if it has any, stay).
                    rs.labels = loaded.labels.clone();
                    if rs.labels.is_none() {
                        rs.request.labels = None;
                    }
                    rs.loaded = loaded;
                    rs.renderer = renderer;
                    rs.pacing.clear();
                    rs.tf_checked = None;
                    if tx.send(volume_msg(&rs)).await.is_err() {
                        return;
                    }
                    if let Some((_, info)) = &rs.labels {
                        if tx.send(labels_msg(info)).await.is_err() {
                            return;
                        }
                    }
                }
                Err(e) => {
                    if tx.send(error(e)).await.is_err() {
                        return;
                    }
                }
            }
        }
        if let Some(path) = p.labels {
            match open_labels(&state, &path, &rs.loaded, &tx).await {
                Ok((labels, info)) => {
                    let l = rs.loaded.clone();
                    let Ok((renderer, labels)) = tokio::task::spawn_blocking(move || {
                        (renderer_of(&l, Some(&labels)), labels)
                    })
                    .await
                    else {
                        return;
                    };
                    rs.renderer = renderer;
                    rs.labels = Some((labels, info.clone()));
                    if tx.send(labels_msg(&info)).await.is_err() {
                        return;
                    }
                }
                Err(e) => {
                    if tx.send(error(e)).await.is_err() {
                        return;
                    }
                }
            }
        }
        if let Some(tf) = p.tf {
            rs.request.tf = tf.clone().into();
            rs.tf = tf;
        }
        for s in &p.settings {
            match crate::protocol::apply_settings(&rs.request, s) {
                Ok(mut req) => {
                    if req.labels.is_some() && rs.labels.is_none() {
                        // (Settings sent for the scan before, or before any label volume: frames go on.)
                        req.labels = None;
                        let msg = "`labels`: no label volume is open over this scan (Open… with \"Open as labels of this scan\")";
                        if tx.send(error(msg)).await.is_err() {
                            return;
                        }
                    }
                    if req.step != rs.request.step || req.isa != rs.request.isa {
                        rs.pacing.clear();
                    }
                    rs.request = req;
                }
                Err(e) => {
                    if tx.send(error(e.to_string())).await.is_err() {
                        return;
                    }
                }
            }
        }
        let Some(view) = p.view else { continue };
        // One render slot per frame, taken in arrival order; a connection's first frame has a lane of its
        // own, so that a new tab is not queued behind every other tab's frames.
        let lane = if first_frame {
            &state.first_frame_slots
        } else {
            &state.render_slots
        };
        let slot = tokio::select! {
            s = lane.clone().acquire_owned() => s,
            _ = shared.gone.notified() => return,
        };
        let Ok(slot) = slot else { return };
        first_frame = false;
        // A client that left while waiting for the slot gets no frame.
        if shared.pending.lock().expect("pending").closed || tx.is_closed() {
            return;
        }
        let (back, packed) = tokio::task::spawn_blocking(move || {
            let _slot = slot;
            let packed = render_frame(&mut rs, &view);
            (rs, packed)
        })
        .await
        .unwrap_or_else(|e| std::panic::resume_unwind(e.into_panic()));
        rs = back;
        let msg = match packed {
            Ok(p) => Message::Binary(p.into()),
            Err(e) => error(e),
        };
        if tx.send(msg).await.is_err() {
            return;
        }
    }
}

/// A loader's progress callback that sends `path`'s progress to the client: about 100 updates per load,
/// dropped when the client is slow.
fn progress_to(tx: mpsc::Sender<Message>, path: String) -> impl Fn(u64, u64) + Send + Sync {
    let last = AtomicU64::new(u64::MAX);
    move |done: u64, total: u64| {
        let pct = done.saturating_mul(100) / total.max(1);
        if last.swap(pct, Ordering::Relaxed) != pct {
            let _ = tx.try_send(text(&ServerMsg::Progress {
                path: path.clone(),
                done,
                total,
            }));
        }
    }
}

/// Loads a segmentation under the root and places it on `loaded`'s scan, sending progress.
async fn open_labels(
    state: &Arc<AppState>,
    rel: &str,
    loaded: &Arc<Loaded>,
    tx: &mpsc::Sender<Message>,
) -> Result<(Arc<LabelVolume>, LabelsInfo), String> {
    let root = state
        .root
        .as_ref()
        .ok_or_else(|| crate::root::RootError::NoRoot.to_string())?;
    let canon = root.resolve(rel).map_err(|e| e.to_string())?;
    let name = root.relative(&canon);
    let (st, l) = (state.clone(), loaded.clone());
    let progress = progress_to(tx.clone(), name.clone());
    tokio::task::spawn_blocking(move || {
        let labels = st
            .load_labels(&canon.to_string_lossy(), &l.volume, &progress)
            .map_err(|e| format!("labels {name}: {e}"))?;
        let info = LabelsInfo::new(&name, &labels, &[]);
        Ok((Arc::new(labels), info))
    })
    .await
    .map_err(|_| "loading labels failed".to_string())?
}

/// Loads a scan under the root (or the phantom for `:demo`), sending progress; shares loaded volumes
/// between connections.
async fn open(
    state: &Arc<AppState>,
    rel: &str,
    tx: &mpsc::Sender<Message>,
) -> Result<Arc<Loaded>, String> {
    let (input, name) = if rel == ":demo" {
        ("demo".to_string(), "demo".to_string())
    } else {
        let root = state
            .root
            .as_ref()
            .ok_or_else(|| crate::root::RootError::NoRoot.to_string())?;
        let canon = root.resolve(rel).map_err(|e| e.to_string())?;
        (canon.to_string_lossy().into_owned(), root.relative(&canon))
    };
    if let Some(l) = state.cached(&input) {
        return Ok(l);
    }
    let st = state.clone();
    let progress = progress_to(tx.clone(), name.clone());
    tokio::task::spawn_blocking(move || st.load(&input, &name, &progress))
        .await
        .map_err(|_| "loading failed".to_string())?
}
