//! Interaction latency of the viewer, measured as the page sees it: a server on loopback over INPUT, a
//! WebSocket client that sends rotate messages and times the frames that answer them.
//!
//! ```text
//! cargo run --release -p brickcast-viewer --example latency -- ../shared/data/lidc-chest-ct-dicom/dicom
//! ```
//! Options: `--size N` (image edge, default 512), `--tf NAME` (default ct-bone), `--moves N` (default 60).
//!
//! Reported: (1) one interactive rotate at a time: message sent → frame received; (2) a drag at 60 Hz with
//! latest-wins (what the page does): latency of each frame that arrives and the frames per second; (3) the
//! refined full-quality frame: request → frame; (4) encoders on one full frame (what is fastest end to end).

use brickcast_viewer::protocol::FrameHeader;
use brickcast_viewer::{image, AppState, Loaded};
use futures_util::{SinkExt, StreamExt};
use std::collections::HashMap;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}
fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * p).round() as usize]
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut input = "demo".to_string();
    let (mut size, mut moves, mut tf_name) = (512usize, 60usize, "ct-bone".to_string());
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--size" => size = it.next().expect("--size N").parse().expect("a size"),
            "--moves" => moves = it.next().expect("--moves N").parse().expect("a count"),
            "--tf" => tf_name = it.next().expect("--tf NAME").clone(),
            other => input = other.to_string(),
        }
    }
    let t = Instant::now();
    let (vol, report) =
        brickcast_formats::load(&input, &Default::default(), &brickcast_formats::no_progress)
            .unwrap_or_else(|e| panic!("{input}: {e}"));
    println!(
        "{input}: {:?} voxels loaded in {:.2} s; image {size}x{size}, tf {tf_name}, step 0.5 (moving: 1.0), {} threads",
        vol.dims(),
        t.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );
    let state = AppState::new(Loaded::new(vol, &report, &input), None, Default::default());
    let addr = brickcast_viewer::spawn("127.0.0.1:0".parse().unwrap(), state.clone()).unwrap();
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .unwrap();
    let tf = brickcast_render::TransferFunction::preset(&tf_name).expect("a preset");
    let mut id = 0u64;
    let mut sent: HashMap<u64, Instant> = HashMap::new();
    let send_view = |ws_id: &mut u64, az: f64, interactive: bool| {
        *ws_id += 1;
        let m = serde_json::json!({"type": "view", "id": *ws_id,
            "camera": {"azimuth": az, "elevation": 10.0},
            "width": size, "height": size, "interactive": interactive});
        (Message::Text(m.to_string().into()), *ws_id)
    };
    // Wait for the volume, then set the TF.
    loop {
        if let Some(Ok(Message::Text(t))) = ws.next().await {
            if t.contains("\"type\":\"volume\"") {
                break;
            }
        }
    }
    let tf_msg = format!(r#"{{"type":"tf","tf":{}}}"#, tf.to_json());
    ws.send(Message::Text(tf_msg.into())).await.unwrap();

    async fn frame(
        ws: &mut tokio_tungstenite::WebSocketStream<
            tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
        >,
    ) -> (FrameHeader, usize, Instant) {
        loop {
            match ws.next().await {
                Some(Ok(Message::Binary(b))) => {
                    let (h, img) = FrameHeader::unpack(&b).unwrap();
                    return (h, img.len(), Instant::now());
                }
                Some(Ok(Message::Text(t))) if t.contains("error") => panic!("{t}"),
                Some(Ok(_)) => continue,
                other => panic!("connection ended: {other:?}"),
            }
        }
    }

    // Warm-up: classification, pools, the interactive cost estimate.
    for (az, inter) in [(0.0, false), (5.0, true), (10.0, true), (15.0, true)] {
        let (m, _) = send_view(&mut id, az, inter);
        ws.send(m).await.unwrap();
        frame(&mut ws).await;
    }

    // (1) One interactive rotate at a time.
    let mut single = Vec::new();
    let mut inter_hdr = None;
    for k in 0..15 {
        let (m, i) = send_view(&mut id, 20.0 + k as f64 * 7.0, true);
        let t0 = Instant::now();
        ws.send(m).await.unwrap();
        let (h, bytes, t1) = frame(&mut ws).await;
        assert_eq!(h.id, i);
        single.push((t1 - t0).as_secs_f64() * 1e3);
        inter_hdr = Some((h, bytes));
    }
    let (ih, ibytes) = inter_hdr.unwrap();

    // (2) A drag at 60 Hz: messages keep coming while frames render; the newest wins.
    let mut lat = Vec::new();
    let mut edges = Vec::new();
    let mut frames = 0usize;
    let t_drag = Instant::now();
    let mut next_send = Instant::now();
    let mut moves_left = moves;
    let mut last_id = 0;
    loop {
        if moves_left > 0 && Instant::now() >= next_send {
            let (m, i) = send_view(&mut id, 140.0 + (moves - moves_left) as f64 * 2.0, true);
            sent.insert(i, Instant::now());
            ws.send(m).await.unwrap();
            last_id = i;
            moves_left -= 1;
            next_send += Duration::from_micros(16_667);
        }
        let wait = next_send.saturating_duration_since(Instant::now());
        let got = if moves_left == 0 {
            Some(frame(&mut ws).await)
        } else {
            tokio::time::timeout(wait, frame(&mut ws)).await.ok()
        };
        if let Some((h, _, t1)) = got {
            frames += 1;
            lat.push((t1 - sent[&h.id]).as_secs_f64() * 1e3);
            edges.push(h.width as f64);
            if moves_left == 0 && h.id == last_id {
                break;
            }
        }
    }
    let drag_s = t_drag.elapsed().as_secs_f64();

    // (3) Refined: a full-quality request after the drag stops.
    let mut refined = Vec::new();
    let mut full_hdr = None;
    for k in 0..7 {
        let (m, i) = send_view(&mut id, 200.0 + k as f64 * 11.0, false);
        let t0 = Instant::now();
        ws.send(m).await.unwrap();
        let (h, bytes, t1) = frame(&mut ws).await;
        assert_eq!(h.id, i);
        refined.push((t1 - t0).as_secs_f64() * 1e3);
        full_hdr = Some((h, bytes));
    }
    let (fh, fbytes) = full_hdr.unwrap();

    println!("\n| what | median ms | p90 ms | image | step | render ms | encode ms | bytes |");
    println!("|---|---:|---:|---|---:|---:|---:|---:|");
    println!(
        "| one rotate (interactive) | {:.0} | {:.0} | {}x{} JPEG | {} | {:.0} | {:.1} | {} |",
        median(&mut single.clone()),
        pct(&mut single, 0.9),
        ih.width,
        ih.height,
        ih.step,
        ih.render_ms,
        ih.encode_ms,
        ibytes
    );
    println!(
        "| drag at 60 Hz, latest wins ({frames} frames for {moves} moves, {:.1} frames/s) | {:.0} | {:.0} | edge median {:.0}, smallest {:.0} | | | | |",
        frames as f64 / drag_s,
        median(&mut lat.clone()),
        pct(&mut lat, 0.9),
        median(&mut edges.clone()),
        pct(&mut edges, 0.0)
    );
    println!(
        "| refined (still) | {:.0} | {:.0} | {}x{} PNG | {} | {:.0} | {:.1} | {} |",
        median(&mut refined.clone()),
        pct(&mut refined, 0.9),
        fh.width,
        fh.height,
        fh.step,
        fh.render_ms,
        fh.encode_ms,
        fbytes
    );

    // (4) Encoders on one full frame.
    let r = brickcast_render::Renderer::new(state.initial.volume.clone());
    let req = brickcast_render::RenderRequest {
        tf: tf.clone().into(),
        camera: brickcast_render::Camera::default().with_azimuth(30.0),
        ..Default::default()
    }
    .with_size(size as u32, size as u32);
    let img = r.render(&req).expect("a valid request").image;
    let rgb = img.to_rgb8();
    println!("\n| encoder ({size}x{size}) | ms (median of 9) | bytes |");
    println!("|---|---:|---:|");
    let row = |name: &str, f: &dyn Fn() -> Vec<u8>| {
        let mut ts = Vec::new();
        let mut n = 0;
        for _ in 0..9 {
            let t = Instant::now();
            n = f().len();
            ts.push(t.elapsed().as_secs_f64() * 1e3);
        }
        println!("| {name} | {:.1} | {n} |", median(&mut ts));
    };
    row("PNG, fast compression (still frames)", &|| {
        image::png(&rgb, size, size)
    });
    row(
        &format!("JPEG quality {} (moving frames)", image::JPEG_QUALITY),
        &|| image::jpeg(&rgb, size, size),
    );
    row("raw RGB (no encoding)", &|| rgb.clone());
}
