//! Helpers shared by the viewer's integration tests: a server on a free loopback port and a WebSocket
//! client that reads text and frame messages.
#![allow(dead_code)]

use brickcast_viewer::protocol::FrameHeader;
use brickcast_viewer::{root::Root, AppState, Loaded};
use futures_util::{SinkExt, StreamExt};
use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;
use tokio_tungstenite::tungstenite::Message;

pub type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// A server over the phantom `demo:DIMS`, optionally with a root.
pub fn server(demo: &str, root: Option<&Path>) -> SocketAddr {
    let (vol, report) =
        brickcast_formats::load(demo, &Default::default(), &brickcast_formats::no_progress)
            .unwrap();
    let state = AppState::new(
        Loaded::new(vol, &report, demo),
        root.map(|r| Root::new(r).unwrap()),
        Default::default(),
    );
    brickcast_viewer::spawn("127.0.0.1:0".parse().unwrap(), state).unwrap()
}

/// Writes a segmentation of the phantom (any size: it covers the same box) on a 64³ grid to `path`: label 1
/// the patient's right half, 2 a ball at the centre, 3 the top eighth.
pub fn write_phantom_labels(path: &Path) {
    let d = [64usize; 3];
    let mut b = brickcast_volume::BrickedVolumeBuilder::new(d, u64::MAX).unwrap();
    b.fill_slices::<(), _>(|w| {
        for y in 0..d[1] {
            for x in 0..d[0] {
                let r2 = [x, y, w.z]
                    .iter()
                    .map(|&v| (v as f64 - 31.5).powi(2))
                    .sum::<f64>();
                w.values[y * d[0] + x] = if r2 < 144.0 {
                    2
                } else if w.z >= 56 {
                    3
                } else if x < 32 {
                    1
                } else {
                    0
                };
            }
        }
        Ok(())
    })
    .unwrap();
    let vol = brickcast_volume::Volume::new(
        b.finish(),
        brickcast_formats::phantom::spacing(d),
        brickcast_formats::phantom::world_from_voxel(d),
        brickcast_volume::ValueEncoding::identity(),
    )
    .unwrap();
    brickcast_formats::write(&vol, path).unwrap();
}

/// A connection to a server over a small phantom with `root` to open scans from, past its first volume message.
pub async fn connected_under(root: &Path) -> Ws {
    let mut ws = connect(server("demo:32x32x32", Some(root))).await;
    until_text(&mut ws, "volume").await;
    ws
}

pub async fn connect(addr: SocketAddr) -> Ws {
    let (ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .unwrap();
    ws
}

pub enum In {
    Text(serde_json::Value),
    Frame(Box<FrameHeader>, Vec<u8>),
    Closed,
}

/// The next message (or Closed), failing after 60 s.
pub async fn next(ws: &mut Ws) -> In {
    loop {
        match tokio::time::timeout(Duration::from_secs(60), ws.next())
            .await
            .expect("no message within 60 s")
        {
            None | Some(Err(_)) => return In::Closed,
            Some(Ok(Message::Text(t))) => return In::Text(serde_json::from_str(&t).unwrap()),
            Some(Ok(Message::Binary(b))) => {
                let (h, img) = FrameHeader::unpack(&b).expect("a frame message");
                return In::Frame(Box::new(h), img.to_vec());
            }
            Some(Ok(Message::Close(_))) => return In::Closed,
            Some(Ok(_)) => continue,
        }
    }
}

/// Reads until a text message of `ty` (frames and other texts before it are returned too).
pub async fn until_text(ws: &mut Ws, ty: &str) -> (serde_json::Value, Vec<In>) {
    let mut seen = Vec::new();
    loop {
        match next(ws).await {
            In::Text(v) if v["type"] == ty => return (v, seen),
            In::Closed => panic!("closed while waiting for `{ty}`"),
            other => seen.push(other),
        }
    }
}

/// Reads until a frame answering `id` arrives; returns it and how many frames came in all.
pub async fn until_frame(ws: &mut Ws, id: u64) -> (FrameHeader, Vec<u8>, usize) {
    let mut frames = 0;
    loop {
        match next(ws).await {
            In::Frame(h, img) => {
                frames += 1;
                if h.id == id {
                    return (*h, img, frames);
                }
            }
            In::Closed => panic!("closed while waiting for frame {id}"),
            In::Text(v) => assert_ne!(v["type"], "error", "unexpected error {v}"),
        }
    }
}

pub async fn send(ws: &mut Ws, v: serde_json::Value) {
    ws.send(Message::Text(v.to_string().into())).await.unwrap();
}

pub fn view(id: u64, azimuth: f64, size: usize, interactive: bool) -> serde_json::Value {
    serde_json::json!({"type": "view", "id": id, "camera": {"azimuth": azimuth}, "width": size,
        "height": size, "interactive": interactive})
}
