//! The viewer under load, on loopback: a server over INPUT and CLIENTS WebSocket clients for SECONDS, then
//! what a fresh client saw and what the server's memory did.
//!
//! ```text
//! cargo run --release -p brickcast-viewer --example load -- ../shared/data/lidc-chest-ct-dicom/dicom
//! ```
//! Options: `--clients N` (default 50), `--seconds S` (default 60), `--rounds N` (default 2: the load again after
//! the clients left, to show that what the allocator keeps is reused rather than grown).
//!
//! The clients, by index modulo 10: 0–5 rotate at 60 Hz (interactive views, frames read as they come);
//! 6 send a view and disconnect mid-frame, over and over; 7 send views at 60 Hz and never read (the server must
//! drop them); 8 send oversized (2 MiB), malformed and binary messages and floods, reconnecting when closed;
//! 9 ask for a still 512² frame every half second. Every 2 s a fresh client connects and times its first
//! still 512² frame. Reported: that time's p50 and p99, frames and disconnections per kind, and the process's
//! resident memory before, at its peak and after the clients have left (the server runs in this process; the
//! clients hold little).

use brickcast_viewer::{AppState, Loaded};
use futures_util::{SinkExt, StreamExt};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

/// Counts the heap bytes in use (resident memory also holds what the allocator keeps for reuse).
struct Counting;
static HEAP: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards every call to the system allocator unchanged; only counts sizes in an atomic.
unsafe impl std::alloc::GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: std::alloc::Layout) -> *mut u8 {
        HEAP.fetch_add(l.size() as u64, Ordering::Relaxed);
        // SAFETY: the caller upholds `alloc`'s contract for `l`.
        unsafe { std::alloc::System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: std::alloc::Layout) {
        HEAP.fetch_sub(l.size() as u64, Ordering::Relaxed);
        // SAFETY: `p` came from `alloc` with layout `l`.
        unsafe { std::alloc::System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Resident memory of this process (`VmRSS`), bytes.
fn rss() -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    s.lines()
        .find(|l| l.starts_with("VmRSS:"))
        .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        .unwrap_or(0)
        * 1024
}

fn view(id: u64, azimuth: f64, size: u32, interactive: bool) -> Message {
    Message::Text(
        serde_json::json!({"type": "view", "id": id, "camera": {"azimuth": azimuth}, "width": size,
            "height": size, "interactive": interactive})
        .to_string()
        .into(),
    )
}

async fn connect(addr: std::net::SocketAddr) -> Option<Ws> {
    tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .ok()
        .map(|(ws, _)| ws)
}

/// Counters per kind of client.
#[derive(Default)]
struct Counts {
    frames: AtomicU64,
    connections: AtomicU64,
    closed_by_server: AtomicU64,
}

/// A connection of one kind of client, counted; after a failed attempt it waits 100 ms (no busy retry).
async fn connect_counted(addr: std::net::SocketAddr, c: &Counts) -> Option<Ws> {
    match connect(addr).await {
        Some(ws) => {
            c.connections.fetch_add(1, Ordering::Relaxed);
            Some(ws)
        }
        None => {
            tokio::time::sleep(Duration::from_millis(100)).await;
            None
        }
    }
}

/// Waits for the frame answering `id`; `None` when the connection ends first or after 60 s.
async fn frame(ws: &mut Ws, id: u64) -> Option<()> {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        match tokio::time::timeout_at(deadline, ws.next()).await.ok()?? {
            Ok(Message::Binary(b)) => {
                let (h, _) = brickcast_viewer::protocol::FrameHeader::unpack(&b)?;
                if h.id == id {
                    return Some(());
                }
            }
            Ok(Message::Close(_)) | Err(_) => return None,
            Ok(_) => {}
        }
    }
}

async fn rotator(addr: std::net::SocketAddr, end: Instant, c: Arc<Counts>) {
    while Instant::now() < end {
        let Some(ws) = connect_counted(addr, &c).await else {
            continue;
        };
        let (mut tx, mut rx) = ws.split();
        let c2 = c.clone();
        let reader = tokio::spawn(async move {
            while let Some(Ok(m)) = rx.next().await {
                if let Message::Binary(_) = m {
                    c2.frames.fetch_add(1, Ordering::Relaxed);
                }
            }
        });
        let mut id = 0;
        let mut tick = tokio::time::interval(Duration::from_micros(16_667));
        while Instant::now() < end {
            tick.tick().await;
            id += 1;
            if tx.send(view(id, id as f64 * 2.0, 512, true)).await.is_err() {
                c.closed_by_server.fetch_add(1, Ordering::Relaxed);
                break;
            }
        }
        let _ = tx.close().await;
        let _ = reader.await;
    }
}

async fn disconnector(addr: std::net::SocketAddr, end: Instant, c: Arc<Counts>, seed: u64) {
    let mut s = seed | 1;
    while Instant::now() < end {
        let Some(mut ws) = connect_counted(addr, &c).await else {
            continue;
        };
        let _ = ws.send(view(1, s as f64 % 360.0, 512, false)).await;
        // Gone while the frame renders: 5 to 200 ms later, without a close handshake.
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        tokio::time::sleep(Duration::from_millis(5 + s % 195)).await;
        drop(ws);
    }
}

async fn non_reader(addr: std::net::SocketAddr, end: Instant, c: Arc<Counts>) {
    while Instant::now() < end {
        let Some(mut ws) = connect_counted(addr, &c).await else {
            continue;
        };
        let mut id = 0;
        let mut tick = tokio::time::interval(Duration::from_micros(16_667));
        // Sends and never reads: the server's writes back up until it gives up on this client.
        loop {
            tick.tick().await;
            if Instant::now() >= end {
                return;
            }
            id += 1;
            match tokio::time::timeout(
                Duration::from_secs(1),
                ws.send(view(id, id as f64, 512, false)),
            )
            .await
            {
                Ok(Ok(())) => {}
                _ => {
                    c.closed_by_server.fetch_add(1, Ordering::Relaxed);
                    break;
                }
            }
        }
    }
}

async fn abuser(addr: std::net::SocketAddr, end: Instant, c: Arc<Counts>) {
    let huge = "x".repeat(2 << 20);
    let mut round = 0u64;
    while Instant::now() < end {
        let Some(mut ws) = connect_counted(addr, &c).await else {
            continue;
        };
        round += 1;
        let msgs: Vec<Message> = match round % 3 {
            // Over the hard limit: the server closes the connection.
            0 => vec![Message::Text(huge.clone().into())],
            // Malformed, wrong types, binary, absurd numbers.
            1 => vec![
                Message::Text("{not json".into()),
                Message::Text(r#"{"type":"view","width":1e300,"height":-1}"#.into()),
                Message::Text(r#"{"type":"settings","request":{"threads":100000}}"#.into()),
                Message::Text(r#"{"type":"tf","tf":{"opacity":[],"color":[]}}"#.into()),
                Message::Binary(vec![0u8; 1000].into()),
                Message::Text("x".repeat(100 << 10).into()),
            ],
            // A flood far over the rate limit.
            _ => (0..2000).map(|i| view(i, i as f64, 64, true)).collect(),
        };
        for m in msgs {
            if ws.send(m).await.is_err() {
                c.closed_by_server.fetch_add(1, Ordering::Relaxed);
                break;
            }
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
        drop(ws);
    }
}

async fn still(addr: std::net::SocketAddr, end: Instant, c: Arc<Counts>) {
    while Instant::now() < end {
        let Some(mut ws) = connect_counted(addr, &c).await else {
            continue;
        };
        let mut id = 0;
        while Instant::now() < end {
            id += 1;
            if ws
                .send(view(id, id as f64 * 10.0, 512, false))
                .await
                .is_err()
            {
                break;
            }
            if frame(&mut ws, id).await.is_none() {
                c.closed_by_server.fetch_add(1, Ordering::Relaxed);
                break;
            }
            c.frames.fetch_add(1, Ordering::Relaxed);
            tokio::time::sleep(Duration::from_millis(500)).await;
        }
    }
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * p).round() as usize]
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let mut input = "demo".to_string();
    let (mut clients, mut seconds, mut rounds) = (50usize, 60.0f64, 2usize);
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--clients" => clients = it.next().expect("--clients N").parse().expect("a count"),
            "--seconds" => seconds = it.next().expect("--seconds S").parse().expect("seconds"),
            "--rounds" => rounds = it.next().expect("--rounds N").parse().expect("a count"),
            other => input = other.to_string(),
        }
    }
    let (vol, report) =
        brickcast_formats::load(&input, &Default::default(), &brickcast_formats::no_progress)
            .unwrap_or_else(|e| panic!("{input}: {e}"));
    let dims = vol.dims();
    let state = AppState::new(Loaded::new(vol, &report, &input), None, Default::default());
    let addr = brickcast_viewer::spawn("127.0.0.1:0".parse().unwrap(), state.clone()).unwrap();
    // The baseline: one client's first frame rendered, so that the server's lazy state exists.
    let mut ws = connect(addr).await.expect("a first connection");
    ws.send(view(1, 0.0, 512, false)).await.unwrap();
    frame(&mut ws, 1).await.expect("a first frame");
    drop(ws);
    tokio::time::sleep(Duration::from_secs(2)).await;
    let rss_before = rss();
    let heap_before = HEAP.load(Ordering::Relaxed);
    println!(
        "{input} {dims:?}: {clients} clients for {seconds} s on {addr}; resident memory before: {:.0} MiB",
        rss_before as f64 / (1 << 20) as f64
    );
    for round in 1..=rounds {
        println!();
        println!("round {round} of {rounds}");
        let kinds = [
            "rotate 60 Hz",
            "disconnect mid-frame",
            "never read",
            "oversized/malformed/flood",
            "still 512² every 0.5 s",
        ];
        let counts: Vec<Arc<Counts>> = (0..kinds.len()).map(|_| Arc::default()).collect();
        let end = Instant::now() + Duration::from_secs_f64(seconds);
        let mut tasks = Vec::new();
        for i in 0..clients {
            let kind = match i % 10 {
                0..=5 => 0,
                6 => 1,
                7 => 2,
                8 => 3,
                _ => 4,
            };
            let c = counts[kind].clone();
            tasks.push(tokio::spawn(async move {
                match kind {
                    0 => rotator(addr, end, c).await,
                    1 => disconnector(addr, end, c, i as u64 * 7919).await,
                    2 => non_reader(addr, end, c).await,
                    3 => abuser(addr, end, c).await,
                    _ => still(addr, end, c).await,
                }
            }));
        }
        // A fresh client every 2 s: its first still frame, from connecting.
        let peak = Arc::new(AtomicU64::new(rss_before));
        let p2 = peak.clone();
        let sampler = tokio::spawn(async move {
            while Instant::now() < end {
                p2.fetch_max(rss(), Ordering::Relaxed);
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        });
        let mut first = Vec::new();
        let mut failed = 0;
        while Instant::now() + Duration::from_secs(2) < end {
            tokio::time::sleep(Duration::from_secs(2)).await;
            let t = Instant::now();
            let Some(mut ws) = connect(addr).await else {
                failed += 1;
                eprintln!("probe: cannot connect");
                continue;
            };
            if ws.send(view(1, 45.0, 512, false)).await.is_err()
                || frame(&mut ws, 1).await.is_none()
            {
                failed += 1;
                eprintln!("probe: no frame after {:.1} s", t.elapsed().as_secs_f64());
                continue;
            }
            first.push(t.elapsed().as_secs_f64() * 1e3);
        }
        for t in tasks {
            let _ = t.await;
        }
        let _ = sampler.await;
        // The clients are gone: the server frees their sessions (a closed or timed-out writer ends each one).
        let mut after = u64::MAX;
        for _ in 0..20 {
            tokio::time::sleep(Duration::from_millis(500)).await;
            after = after.min(rss());
        }
        let heap_after = HEAP.load(Ordering::Relaxed);
        let open_after = state.connections();
        let mib = |b: u64| b as f64 / (1 << 20) as f64;
        println!();
        println!(
            "| fresh client, first 512² still frame | p50 ms | p99 ms | max ms | probes | failed |"
        );
        println!("|---|---:|---:|---:|---:|---:|");
        let n = first.len();
        if n > 0 {
            let (p50, p99, max) = (
                pct(&mut first, 0.5),
                pct(&mut first, 0.99),
                pct(&mut first, 1.0),
            );
            println!("| during the load | {p50:.0} | {p99:.0} | {max:.0} | {n} | {failed} |");
        } else {
            println!("| during the load | – | – | – | 0 | {failed} |");
        }
        println!();
        println!("| clients | connections | frames received | closed by the server |");
        println!("|---|---:|---:|---:|");
        for (k, c) in kinds.iter().zip(&counts) {
            println!(
                "| {k} | {} | {} | {} |",
                c.connections.load(Ordering::Relaxed),
                c.frames.load(Ordering::Relaxed),
                c.closed_by_server.load(Ordering::Relaxed)
            );
        }
        println!();
        println!(
            "heap in use: before {:.1} MiB, after the clients left {:.1} MiB ({:+.1}%); connections still open: {open_after}",
            mib(heap_before),
            mib(heap_after),
            100.0 * (heap_after as f64 / heap_before as f64 - 1.0)
        );
        println!(
            "resident memory: before {:.0} MiB, peak {:.0} MiB, after the clients left {:.0} MiB ({:+.1}% of before; \
             the allocator keeps freed pages for reuse)",
            mib(rss_before),
            mib(peak.load(Ordering::Relaxed)),
            mib(after),
            100.0 * (after as f64 / rss_before as f64 - 1.0)
        );
    }
}
