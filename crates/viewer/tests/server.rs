//! The viewer's server over real WebSockets: frames, latest-wins, bad input, path traversal, disconnects,
//! several clients, and opening a real scan under the root.

mod common;
use common::*;
use futures_util::SinkExt;
use serde_json::json;
use tokio_tungstenite::tungstenite::Message;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hello_volume_and_frames() {
    let addr = server("demo:64x64x64", None);
    let mut ws = connect(addr).await;
    let (hello, _) = until_text(&mut ws, "hello").await;
    assert_eq!(hello["presets"].as_array().unwrap().len(), 4);
    assert_eq!(hello["can_open"], false);
    let (vol, _) = until_text(&mut ws, "volume").await;
    assert_eq!(vol["info"]["dims"], json!([64, 64, 64]));
    assert_eq!(
        vol["histogram"]["counts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_u64().unwrap())
            .sum::<u64>(),
        64 * 64 * 64
    );
    assert_eq!(vol["tf"]["name"], "ct-bone");

    // A still frame: PNG at full size.
    send(&mut ws, view(1, 0.0, 96, false)).await;
    let (h, img, _) = until_frame(&mut ws, 1).await;
    assert_eq!((h.format.as_str(), h.width, h.height), ("png", 96, 96));
    assert_eq!(&img[1..4], b"PNG");
    assert!(h.counters.samples_taken > 0);

    // An interactive frame: JPEG, fewer rays, a larger step, shown at the requested size.
    send(&mut ws, view(2, 40.0, 96, true)).await;
    let (h, img, _) = until_frame(&mut ws, 2).await;
    assert_eq!(h.format, "jpeg");
    assert_eq!(&img[..2], &[0xFF, 0xD8]);
    assert!(h.width <= 96 && h.width >= 24, "{}", h.width);
    assert_eq!((h.display_width, h.display_height), (96, 96));
    assert_eq!(h.step, 1.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn newest_view_wins_and_nothing_queues() {
    let addr = server("demo:128x128x128", None);
    let mut ws = connect(addr).await;
    until_text(&mut ws, "volume").await;
    // 60 requests at once: the server renders the first, then only the newest that waited.
    for id in 1..=60 {
        send(&mut ws, view(id, id as f64 * 3.0, 256, false)).await;
    }
    let (h, _, frames) = until_frame(&mut ws, 60).await;
    assert_eq!(h.id, 60);
    assert!(frames < 10, "{frames} frames rendered for 60 requests");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_and_oversized_messages_get_errors() {
    let addr = server("demo:64x64x64", None);
    let mut ws = connect(addr).await;
    until_text(&mut ws, "volume").await;
    for bad in [
        "not json".to_string(),
        "{}".into(),
        json!({"type": "view", "width": 0, "height": 10}).to_string(),
        json!({"type": "view", "width": 10, "height": 10, "camera": {"zoom": "big"}}).to_string(),
        json!({"type": "view", "width": 10, "height": 10, "camera": {"azimuth": "NaN"}})
            .to_string(),
        json!({"type": "tf", "tf": {"opacity": [[0, 2]], "color": [[0, 1, 1, 1]]}}).to_string(),
        json!({"type": "settings", "request": {"step": 100}}).to_string(),
        json!({"type": "settings", "request": {"no_such_setting": true}}).to_string(),
        json!({"type": "launch", "what": "missiles"}).to_string(),
        // Over the 64 KiB soft limit: an error reply, the connection stays.
        json!({"type": "list", "dir": "x".repeat(100_000)}).to_string(),
    ] {
        ws.send(Message::Text(bad.clone().into())).await.unwrap();
        let (e, _) = until_text(&mut ws, "error").await;
        assert!(!e["message"].as_str().unwrap().is_empty(), "{bad}");
    }
    ws.send(Message::Binary(vec![1, 2, 3].into()))
        .await
        .unwrap();
    until_text(&mut ws, "error").await;
    // Still usable.
    send(&mut ws, view(5, 0.0, 32, false)).await;
    until_frame(&mut ws, 5).await;

    // Over the 1 MiB hard limit: the connection is closed, the server goes on.
    let huge = "y".repeat(2 << 20);
    let _ = ws.send(Message::Text(huge.into())).await;
    loop {
        if let In::Closed = next(&mut ws).await {
            break;
        }
    }
    let mut ws2 = connect(addr).await;
    until_text(&mut ws2, "volume").await;
    send(&mut ws2, view(1, 0.0, 32, false)).await;
    until_frame(&mut ws2, 1).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn message_floods_are_rate_limited() {
    let addr = server("demo:64x64x64", None);
    let mut ws = connect(addr).await;
    until_text(&mut ws, "volume").await;
    for _ in 0..1000 {
        send(
            &mut ws,
            json!({"type": "settings", "request": {"step": 0.5}}),
        )
        .await;
    }
    let (e, _) = until_text(&mut ws, "error").await;
    assert!(e["message"].as_str().unwrap().contains("too many messages"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn disconnect_mid_render_leaves_the_server_serving() {
    let addr = server("demo:128x128x128", None);
    for _ in 0..3 {
        let mut ws = connect(addr).await;
        until_text(&mut ws, "volume").await;
        send(&mut ws, view(1, 10.0, 1024, false)).await;
        // Gone while the frame renders.
        drop(ws);
    }
    let mut ws = connect(addr).await;
    until_text(&mut ws, "volume").await;
    send(&mut ws, view(9, 0.0, 64, false)).await;
    until_frame(&mut ws, 9).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_tabs_render_at_once() {
    let addr = server("demo:64x64x64", None);
    let (mut a, mut b) = (connect(addr).await, connect(addr).await);
    until_text(&mut a, "volume").await;
    until_text(&mut b, "volume").await;
    send(&mut a, view(1, 0.0, 64, false)).await;
    send(&mut b, view(1, 90.0, 64, false)).await;
    // Different TFs per tab: classification is per connection.
    let tf = brickcast_render::TransferFunction::preset("ct-soft-tissue").unwrap();
    send(&mut b, json!({"type": "tf", "tf": serde_json::from_str::<serde_json::Value>(&tf.to_json()).unwrap()})).await;
    send(&mut b, view(2, 90.0, 64, false)).await;
    let (_, ia, _) = until_frame(&mut a, 1).await;
    let (_, ib1, _) = until_frame(&mut b, 1).await;
    let (_, ib2, _) = until_frame(&mut b, 2).await;
    assert_ne!(ia, ib1);
    assert_ne!(ib1, ib2);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn path_traversal_is_refused() {
    let base = std::env::temp_dir().join(format!("brickcast-viewer-root-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    std::fs::create_dir_all(base.join("root/scans")).unwrap();
    std::fs::create_dir_all(base.join("outside")).unwrap();
    std::fs::write(base.join("outside/secret.nii"), b"not yours").unwrap();
    std::os::unix::fs::symlink(base.join("outside"), base.join("root/escape")).unwrap();
    let addr = server("demo:32x32x32", Some(&base.join("root")));
    let mut ws = connect(addr).await;
    let (hello, _) = until_text(&mut ws, "hello").await;
    assert_eq!(hello["can_open"], true);
    until_text(&mut ws, "volume").await;
    let secret = base.join("outside/secret.nii");
    for (msg, why) in [
        (
            json!({"type": "open", "path": "../outside/secret.nii"}),
            "not a path relative",
        ),
        (
            json!({"type": "open", "path": "scans/../../outside/secret.nii"}),
            "not a path relative",
        ),
        (
            json!({"type": "open", "path": secret.to_str().unwrap()}),
            "not a path relative",
        ),
        (
            json!({"type": "open", "path": "/etc/passwd"}),
            "not a path relative",
        ),
        (
            json!({"type": "open", "path": "escape/secret.nii"}),
            "outside the root",
        ),
        (json!({"type": "list", "dir": ".."}), "not a path relative"),
        (json!({"type": "list", "dir": "escape"}), "outside the root"),
        (
            json!({"type": "open", "path": "missing.nii"}),
            "missing.nii",
        ),
    ] {
        send(&mut ws, msg.clone()).await;
        let (e, _) = until_text(&mut ws, "error").await;
        let m = e["message"].as_str().unwrap();
        assert!(m.contains(why), "{msg}: {m}");
        assert!(!m.contains("not yours"));
    }
    send(&mut ws, json!({"type": "list", "dir": ""})).await;
    let (l, _) = until_text(&mut ws, "listing").await;
    // `escape` leads outside and is not listed.
    assert_eq!(
        l["entries"],
        json!([{"name": "scans", "path": "scans", "kind": "dir"}])
    );
    let _ = std::fs::remove_dir_all(&base);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn opens_a_real_dicom_series_under_the_root_with_progress() {
    let Some(data) = brickcast_testing::data_dir() else {
        return;
    };
    let mut ws = connected_under(&data).await;
    send(
        &mut ws,
        json!({"type": "list", "dir": "lidc-chest-ct-dicom"}),
    )
    .await;
    let (l, _) = until_text(&mut ws, "listing").await;
    let dicom = l["entries"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["kind"] == "dicom")
        .expect("the DICOM folder is marked")
        .clone();
    send(&mut ws, json!({"type": "open", "path": dicom["path"]})).await;
    let (v, before) = until_text(&mut ws, "volume").await;
    let progress = before
        .iter()
        .filter(|m| matches!(m, In::Text(t) if t["type"] == "progress"))
        .count();
    assert!(progress >= 2, "{progress} progress messages");
    assert_eq!(v["info"]["dims"][0], 512);
    assert_eq!(v["info"]["modality"], "CT");
    assert_eq!(v["tf"]["name"], "ct-bone");
    send(&mut ws, view(3, 30.0, 128, false)).await;
    let (h, _, _) = until_frame(&mut ws, 3).await;
    assert!(h.counters.samples_visible > 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn issue13_open_lists_and_opens_compressed_series() {
    let Some(data) = brickcast_testing::data_dir() else {
        return;
    };
    let mut ws = connected_under(&data).await;
    send(
        &mut ws,
        json!({"type": "list", "dir": "lidc-chest-ct-compressed-dicom"}),
    )
    .await;
    let (l, _) = until_text(&mut ws, "listing").await;
    let dicom: Vec<String> = l["entries"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["kind"] == "dicom")
        .map(|e| e["path"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(dicom.len(), 3, "{l}");
    for (k, path) in dicom.iter().enumerate() {
        send(&mut ws, json!({"type": "open", "path": path})).await;
        let (v, _) = until_text(&mut ws, "volume").await;
        assert_eq!(v["info"]["dims"], json!([512, 512, 64]), "{path}");
        let ts = v["info"]["transfer_syntax"].as_str().unwrap_or_default();
        assert!(ts.contains("JPEG") || ts.contains("RLE"), "{path}: {ts}");
        let seq = 10 + k as u64;
        send(&mut ws, view(seq, 30.0, 96, false)).await;
        let (h, _, _) = until_frame(&mut ws, seq).await;
        assert!(h.counters.samples_visible > 0, "{path}");
    }
}

/// A WebSocket handshake to `addr` with the given `Host` and `Origin` headers; the HTTP status it got.
async fn handshake_status(addr: std::net::SocketAddr, host: &str, origin: Option<&str>) -> u16 {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    use tokio_tungstenite::tungstenite::http::HeaderValue;
    let mut req = format!("ws://{addr}/ws").into_client_request().unwrap();
    req.headers_mut()
        .insert("host", HeaderValue::from_str(host).unwrap());
    if let Some(o) = origin {
        req.headers_mut()
            .insert("origin", HeaderValue::from_str(o).unwrap());
    }
    match tokio_tungstenite::connect_async(req).await {
        Ok((_, resp)) => resp.status().as_u16(),
        Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => resp.status().as_u16(),
        Err(e) => panic!("handshake failed otherwise: {e}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn issue12_other_web_pages_and_rebound_names_cannot_open_the_websocket() {
    let addr = server("demo:32x32x32", None);
    let own = format!("127.0.0.1:{}", addr.port());
    let local = format!("localhost:{}", addr.port());
    // The viewer's own page, and clients that are not browsers (no Origin).
    assert_eq!(
        handshake_status(addr, &own, Some(&format!("http://{own}"))).await,
        101
    );
    assert_eq!(
        handshake_status(addr, &local, Some(&format!("http://{local}"))).await,
        101
    );
    assert_eq!(handshake_status(addr, &own, None).await, 101);
    // Cross-site WebSocket hijacking: another site's page in the same browser.
    assert_eq!(
        handshake_status(addr, &own, Some("http://evil.example")).await,
        403
    );
    assert_eq!(handshake_status(addr, &own, Some("null")).await, 403);
    assert_eq!(
        handshake_status(addr, &own, Some("http://127.0.0.1:1")).await,
        403
    );
    // DNS rebinding: a foreign name that resolves to loopback.
    let rebound = format!("evil.example:{}", addr.port());
    assert_eq!(
        handshake_status(addr, &rebound, Some(&format!("http://{rebound}"))).await,
        403
    );
    assert_eq!(handshake_status(addr, &rebound, None).await, 403);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn issue12_error_replies_name_paths_relative_to_the_root() {
    let base = std::env::temp_dir().join(format!("brickcast-viewer-redact-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    std::fs::create_dir_all(base.join("root/scans")).unwrap();
    std::fs::write(base.join("root/scans/bad.nii"), b"not a NIfTI header").unwrap();
    let addr = server("demo:32x32x32", Some(&base.join("root")));
    let mut ws = connect(addr).await;
    until_text(&mut ws, "volume").await;
    send(&mut ws, json!({"type": "open", "path": "scans/bad.nii"})).await;
    let (e, _) = until_text(&mut ws, "error").await;
    let m = e["message"].as_str().unwrap();
    let abs = base.canonicalize().unwrap();
    assert!(m.contains("scans/bad.nii"), "{m}");
    assert!(!m.contains(abs.to_str().unwrap()), "an absolute path: {m}");
    let _ = std::fs::remove_dir_all(&base);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn issue12_warnings_reach_the_status_line() {
    let Some(data) = brickcast_testing::data_dir() else {
        return;
    };
    let mut ws = connected_under(&data).await;
    // A file without orientation: the volume's info and every frame say that identity was assumed, with the
    // path relative to the root.
    send(
        &mut ws,
        json!({"type": "open", "path": "vtk-headsq-raw/quarter.nhdr"}),
    )
    .await;
    let (v, _) = until_text(&mut ws, "volume").await;
    let w = v["info"]["warnings"][0]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(
        w.contains("identity assumed") && w.starts_with("vtk-headsq-raw/quarter.nhdr"),
        "{v}"
    );
    send(&mut ws, view(1, 0.0, 64, false)).await;
    let (h, _, _) = until_frame(&mut ws, 1).await;
    assert_eq!(h.warnings, vec![w.clone()]);
    // A transfer function that shows nothing of the values 0..3926 of this scan.
    let tf = json!({"name": "above", "units": "data", "opacity": [[5000, 0], [6000, 1]],
        "color": [[5000, 1, 1, 1], [6000, 1, 1, 1]]});
    send(&mut ws, json!({"type": "tf", "tf": tf})).await;
    send(&mut ws, view(2, 0.0, 64, false)).await;
    let (h, _, _) = until_frame(&mut ws, 2).await;
    assert_eq!(h.warnings.len(), 2, "{:?}", h.warnings);
    assert!(h.warnings[1].contains("zero opacity"), "{:?}", h.warnings);
}

/// Issue #14: a segmentation opened under the root over the scan shown: its labels listed, placed by world
/// coordinates (the TotalSegmentator NIfTI over its JPEG 2000 DICOM series), shown as the request says; a file
/// that is no segmentation is an error naming it, and the connection goes on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn issue14_opens_a_label_volume_over_the_scan() {
    let Some(data) = brickcast_testing::data_dir() else {
        return;
    };
    let mut ws = connected_under(&data).await;
    // Labels before any frame asked for them: no label volume yet.
    send(
        &mut ws,
        json!({"type": "settings", "request": {"labels": {"display": "surfaces"}}}),
    )
    .await;
    send(&mut ws, view(1, 0.0, 64, false)).await;
    let (e, _) = until_text(&mut ws, "error").await;
    assert!(
        e["message"].as_str().unwrap().contains("no label volume"),
        "{e}"
    );
    send(
        &mut ws,
        json!({"type": "settings", "request": {"labels": null}}),
    )
    .await;
    send(
        &mut ws,
        json!({"type": "open", "path": "totalseg-ct-dicom-seg/dicom"}),
    )
    .await;
    until_text(&mut ws, "volume").await;
    send(&mut ws, view(2, 0.0, 96, false)).await;
    let (plain, _, _) = until_frame(&mut ws, 2).await;
    send(
        &mut ws,
        json!({"type": "labels", "path": "totalseg-ct-dicom-seg/example_seg_dicom.nii.gz"}),
    )
    .await;
    let (l, _) = until_text(&mut ws, "labels").await;
    let labels = l["info"]["labels"].as_array().unwrap();
    assert_eq!(labels.len(), 31, "{l}");
    assert!(labels.iter().all(|x| x["voxels"].as_u64().unwrap() > 0));
    assert_eq!(
        l["info"]["name"],
        "totalseg-ct-dicom-seg/example_seg_dicom.nii.gz"
    );
    send(
        &mut ws,
        json!({"type": "settings", "request": {"labels": {"display": "surfaces"}}}),
    )
    .await;
    send(&mut ws, view(3, 0.0, 96, false)).await;
    let (surf, _, _) = until_frame(&mut ws, 3).await;
    assert!(surf.counters.samples_visible > 0);
    assert_ne!(
        surf.counters.samples_taken, plain.counters.samples_taken,
        "the surfaces frame is the scan's"
    );
    // A CT is no segmentation: thousands of distinct values.
    send(
        &mut ws,
        json!({"type": "labels", "path": "vtk-headsq-raw/quarter.nhdr"}),
    )
    .await;
    let (e, _) = until_text(&mut ws, "error").await;
    let m = e["message"].as_str().unwrap();
    assert!(
        m.contains("labels vtk-headsq-raw") && !m.contains(&*data.to_string_lossy()),
        "{m}"
    );
    // The labels placed before still show.
    send(&mut ws, view(4, 0.0, 96, false)).await;
    let (again, _, _) = until_frame(&mut ws, 4).await;
    assert_eq!(again.counters.samples_taken, surf.counters.samples_taken);
}
