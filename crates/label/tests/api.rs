//! The labelling server's API: a dataset started from bare images, saves
//! that land in labels.json at once, every bad request answered with 4xx,
//! no file outside the dataset served, concurrent saves that never corrupt
//! the file; and the real server over a socket.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};

use itertag_core::Dataset;
use itertag_label::{LabelOptions, LabelServer, Prelabels, State, api, setup};
use itertag_synth::{DatasetRequest, SceneOptions, write_dataset};
use serde_json::{Value, json};

fn config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/knuckle.json")
}

/// Renders `n` knuckle images and copies only the images into `bare`.
fn bare_images(tmp: &Path, n: usize) -> (Dataset, PathBuf) {
    let rendered = tmp.join("rendered");
    write_dataset(
        &DatasetRequest {
            config_path: config(),
            out: rendered.clone(),
            images: n,
            train: n,
            seed: 21,
            scene: SceneOptions::default(),
            repeats: 1,
            threads: 1,
            force: false,
            impostor: None,
        },
        &|| {},
    )
    .expect("render");
    let truth = Dataset::load(&rendered).expect("rendered dataset");
    let bare = tmp.join("bare");
    std::fs::create_dir_all(bare.join("images")).expect("mkdir");
    for image in &truth.images {
        std::fs::copy(truth.image_path(image), bare.join(&image.file)).expect("copy");
    }
    (truth, bare)
}

fn body(reply: &api::Reply) -> Value {
    serde_json::from_slice(&reply.body).expect("JSON reply")
}

fn put(state: &State, index: usize, value: &Value) -> api::Reply {
    api::handle(
        state,
        "PUT",
        &format!("/api/images/{index}"),
        value.to_string().as_bytes(),
    )
}

#[test]
fn a_bare_folder_becomes_a_dataset_and_saves_land_at_once() {
    let tmp = tempfile::tempdir().expect("tmp");
    let (truth, bare) = bare_images(tmp.path(), 3);

    // Without a config there is nothing to start from.
    let err = setup::prepare(&bare, None).expect_err("needs --config");
    assert!(err.to_string().contains("--config"), "{err}");

    let (dataset, added, _) = setup::prepare(&bare, Some(&config())).expect("prepare");
    assert_eq!(added, 0, "all images went into the new labels.json");
    assert_eq!(dataset.images.len(), 3);
    assert!(
        dataset
            .images
            .iter()
            .all(|i| !i.labelled && i.object_to_camera.is_none())
    );
    assert!(bare.join("constellation.json").is_file());
    let on_disk: Value =
        serde_json::from_str(&std::fs::read_to_string(bare.join("labels.json")).expect("read"))
            .expect("json");
    assert_eq!(on_disk["format"], "itertag-dataset/1");
    assert_eq!(on_disk["images"][0]["pose"], Value::Null);
    assert_eq!(on_disk["images"][0]["labelled"], false);

    let state = State::new(dataset, Prelabels::None);
    let d = body(&api::handle(&state, "GET", "/api/dataset", b""));
    assert_eq!(d["images"].as_array().map(Vec::len), Some(3));
    assert_eq!(
        d["constellation"]["markers"].as_array().map(Vec::len),
        Some(5)
    );

    let image = body(&api::handle(&state, "GET", "/api/images/0?x=1", b""));
    assert_eq!(
        (image["width"].as_u64(), image["height"].as_u64()),
        (Some(720), Some(576))
    );
    let candidates = image["candidates"].as_array().expect("candidates");
    assert!(!candidates.is_empty());
    // The candidate nearest each visible true mark gets its id.
    let label = &truth.images[0];
    let mut markers = Vec::new();
    for m in label.markers.iter().filter(|m| m.visible) {
        let t = m.centre_px.expect("centre");
        let best = candidates
            .iter()
            .min_by(|a, b| {
                let d = |c: &Value| {
                    (c["x"].as_f64().unwrap_or(0.0) - t.x)
                        .hypot(c["y"].as_f64().unwrap_or(0.0) - t.y)
                };
                d(a).total_cmp(&d(b))
            })
            .expect("a candidate");
        markers.push(json!({"id": m.id, "x": best["x"], "y": best["y"]}));
    }
    let reply = put(
        &state,
        0,
        &json!({"revision": 0, "markers": markers, "split": "test"}),
    );
    assert_eq!(
        reply.status,
        200,
        "{}",
        String::from_utf8_lossy(&reply.body)
    );
    assert_eq!(body(&reply)["revision"], 1);

    // On disk at once, and readable by the dataset loader.
    let saved = Dataset::load(&bare).expect("labels.json still valid");
    let image = &saved.images[0];
    assert!(image.labelled);
    assert_eq!(image.split, itertag_core::Split::Test);
    for m in label.markers.iter().filter(|m| m.visible) {
        let got = image.marker(m.id).expect("id");
        assert!(got.visible);
        let d = (got.centre_px.expect("x, y") - m.centre_px.expect("truth")).norm();
        assert!(d < 3.0, "mark {} saved {d:.2} px from the truth", m.id);
    }
    assert!(!saved.images[1].labelled, "other images untouched");
    assert!(
        image.markers.iter().all(|m| !m.difficult),
        "difficult defaults to false"
    );

    // A person marks a mark difficult: saved, read back by GET and the loader.
    let mut with_difficult = markers.clone();
    with_difficult[0]["difficult"] = json!(true);
    let first_id = with_difficult[0]["id"].as_u64().expect("id") as u32;
    let reply = put(
        &state,
        0,
        &json!({"revision": 1, "markers": with_difficult}),
    );
    assert_eq!(
        reply.status,
        200,
        "{}",
        String::from_utf8_lossy(&reply.body)
    );
    let echoed = body(&reply);
    let flag = |v: &Value, id: u32| {
        v["markers"]
            .as_array()
            .and_then(|ms| ms.iter().find(|m| m["id"] == id))
            .map(|m| m["difficult"].clone())
    };
    assert_eq!(flag(&echoed, first_id), Some(json!(true)));
    let got = body(&api::handle(&state, "GET", "/api/images/0", b""));
    assert_eq!(flag(&got, first_id), Some(json!(true)));
    let reloaded = Dataset::load(&bare).expect("valid with difficult");
    let m = reloaded.images[0].marker(first_id).expect("id");
    assert!(m.visible && m.difficult);
    assert_eq!(
        reloaded.images[0]
            .markers
            .iter()
            .filter(|m| m.difficult)
            .count(),
        1
    );
    // Not a boolean: refused, nothing changed.
    let mut bad = markers.clone();
    bad[0]["difficult"] = json!("yes");
    let reply = put(&state, 0, &json!({"revision": 2, "markers": bad}));
    assert_eq!(reply.status, 400);
    assert!(
        body(&reply)["error"]
            .as_str()
            .is_some_and(|e| e.contains("difficult"))
    );
    // Saved again without the flag: cleared.
    let reply = put(&state, 0, &json!({"revision": 2, "markers": markers}));
    assert_eq!(reply.status, 200);
    assert!(
        Dataset::load(&bare).expect("load").images[0]
            .markers
            .iter()
            .all(|m| !m.difficult)
    );
    let saved = Dataset::load(&bare).expect("load");

    // A stale revision (another tab) is refused with the current labels.
    let stale = put(&state, 0, &json!({"revision": 0, "markers": []}));
    assert_eq!(stale.status, 409);
    assert_eq!(body(&stale)["current"]["revision"], 3);
    assert_eq!(
        Dataset::load(&bare).expect("load").images[0],
        saved.images[0]
    );

    // Images added to the folder later are appended on the next start.
    std::fs::copy(
        bare.join(&truth.images[2].file),
        bare.join("images/extra.png"),
    )
    .expect("copy");
    let (again, added, _) = setup::prepare(&bare, None).expect("prepare again");
    assert_eq!(added, 1);
    assert_eq!(again.images.len(), 4);
    assert!(again.images[0].labelled, "labels kept");
}

#[test]
fn bad_requests_get_4xx_and_nothing_outside_the_folder_is_served() {
    let tmp = tempfile::tempdir().expect("tmp");
    let (_, bare) = bare_images(tmp.path(), 2);
    let (mut dataset, _, _) = setup::prepare(&bare, Some(&config())).expect("prepare");
    // An entry pointing outside the dataset folder (a hand-edited file).
    std::fs::write(tmp.path().join("secret.png"), b"secret").expect("write");
    let mut outside = dataset.images[1].clone();
    outside.file = "../secret.png".into();
    dataset.images.push(outside);
    dataset.save().expect("save");
    let dataset = Dataset::load(&bare).expect("load");
    let state = State::new(dataset, Prelabels::None);

    let status =
        |method: &str, path: &str, body: &[u8]| api::handle(&state, method, path, body).status;
    assert_eq!(status("GET", "/api/images/2/image.png", b""), 403);
    assert_eq!(status("GET", "/api/images/2", b""), 403);
    assert_eq!(status("GET", "/../secret.png", b""), 404);
    assert_eq!(status("GET", "/api/images/..%2Fsecret.png", b""), 404);
    assert_eq!(status("GET", "/api/images/7", b""), 404);
    assert_eq!(status("GET", "/api/images/-1", b""), 404);
    assert_eq!(
        status("GET", "/api/images/99999999999999999999999", b""),
        404
    );
    assert_eq!(status("GET", "/nothing", b""), 404);
    assert_eq!(status("DELETE", "/api/images/0", b""), 405);
    assert_eq!(status("POST", "/api/dataset", b""), 405);
    assert_eq!(status("GET", "/api/images/0/image.png", b""), 200);
    for page in ["/", "/app.js", "/app.css"] {
        assert_eq!(status("GET", page, b""), 200, "{page}");
    }
    let bad_puts: [(&[u8], &str); 8] = [
        (b"{ not json", "not JSON"),
        (br#"{"markers": []}"#, "revision"),
        (br#"{"revision": 0}"#, "markers"),
        (br#"{"revision": 0, "markers": [{"id": 9, "x": 1, "y": 1}]}"#, "not an id"),
        (br#"{"revision": 0, "markers": [{"id": 1, "x": 5000, "y": 1}]}"#, "inside"),
        (br#"{"revision": 0, "markers": [{"id": 1, "x": 1}]}"#, "inside"),
        (
            br#"{"revision": 0, "markers": [{"id": 1, "x": 1, "y": 1}, {"id": 1, "x": 2, "y": 2}]}"#,
            "twice",
        ),
        (br#"{"revision": 0, "markers": [], "split": "val"}"#, "split"),
    ];
    for (request, expected) in bad_puts {
        let reply = api::handle(&state, "PUT", "/api/images/0", request);
        assert_eq!(reply.status, 400, "{}", String::from_utf8_lossy(request));
        let message = body(&reply)["error"].as_str().unwrap_or("").to_string();
        assert!(message.contains(expected), "{message:?} lacks {expected:?}");
    }
    let huge = vec![b' '; api::MAX_BODY_BYTES + 1];
    assert_eq!(status("PUT", "/api/images/0", &huge), 413);
    assert!(
        !Dataset::load(&bare).expect("load").images[0].labelled,
        "no bad request changed the labels"
    );
}

#[test]
fn concurrent_saves_on_many_images_all_land_and_the_file_stays_whole() {
    let tmp = tempfile::tempdir().expect("tmp");
    let (_, bare) = bare_images(tmp.path(), 4);
    let (dataset, _, _) = setup::prepare(&bare, Some(&config())).expect("prepare");
    let state = State::new(dataset, Prelabels::None);
    std::thread::scope(|s| {
        for index in 0..4 {
            let state = &state;
            s.spawn(move || {
                for revision in 0..5u64 {
                    let x = 100.0 + revision as f64;
                    let reply = put(
                        state,
                        index,
                        &json!({"revision": revision, "markers": [{"id": 1, "x": x, "y": 50.0}]}),
                    );
                    assert_eq!(reply.status, 200);
                }
            });
        }
    });
    let saved = Dataset::load(&bare).expect("labels.json whole");
    for image in &saved.images {
        assert!(image.labelled);
        let m = image.marker(1).and_then(|m| m.centre_px).expect("mark 1");
        assert_eq!(m.x, 104.0, "the last save of {}", image.file);
    }
    let leftovers: Vec<_> = std::fs::read_dir(&bare)
        .expect("list")
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

fn http(address: std::net::SocketAddr, request: &str) -> (u16, String) {
    let mut stream = TcpStream::connect(address).expect("connect");
    stream.write_all(request.as_bytes()).expect("send");
    let mut text = String::new();
    stream.read_to_string(&mut text).expect("read");
    let code = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (code, text)
}

#[test]
fn the_server_answers_on_loopback_refuses_foreign_hosts_and_locks_the_folder() {
    let tmp = tempfile::tempdir().expect("tmp");
    let (_, bare) = bare_images(tmp.path(), 1);
    let options = LabelOptions {
        dataset: bare.clone(),
        config: Some(config()),
        filter: None,
        model: None,
        address: "127.0.0.1:0".into(),
    };
    let server = LabelServer::start(&options).expect("start");
    assert!(server.address().ip().is_loopback());
    let a = server.address();
    let (code, text) = http(
        a,
        &format!("GET /api/dataset HTTP/1.1\r\nHost: {a}\r\nConnection: close\r\n\r\n"),
    );
    assert_eq!(code, 200, "{text}");
    assert!(text.contains("\"knuckle\""));
    let (code, _) = http(
        a,
        "GET /api/dataset HTTP/1.1\r\nHost: attacker.example\r\nConnection: close\r\n\r\n",
    );
    assert_eq!(code, 403);
    let (code, _) = http(
        a,
        &format!(
            "PUT /api/images/0 HTTP/1.1\r\nHost: {a}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
            api::MAX_BODY_BYTES + 10
        ),
    );
    assert_eq!(code, 413);
    let (code, _) = http(a, "garbage\r\n\r\n");
    assert!(
        code == 0 || (400..500).contains(&code),
        "garbage request: {code}"
    );
    // Still serving after all that.
    let (code, _) = http(
        a,
        "GET / HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n",
    );
    assert_eq!(code, 200);

    // A second server on the same folder is refused while the first runs.
    let second = LabelServer::start(&options).err().expect("locked");
    assert!(second.to_string().contains("another"), "{second}");
    server.stop();
    assert!(
        !bare.join(itertag_label::LOCK_FILE).exists(),
        "lock removed"
    );
    LabelServer::start(&options).expect("free again").stop();
}

#[test]
fn a_folder_without_images_is_refused_and_left_untouched() {
    let tmp = tempfile::tempdir().expect("tmp");
    std::fs::write(tmp.path().join("notes.txt"), "no images here").expect("write");
    let err = setup::prepare(tmp.path(), Some(&config())).expect_err("no images");
    assert!(err.to_string().contains("no PNG"), "{err}");
    let names: Vec<_> = std::fs::read_dir(tmp.path())
        .expect("list")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, vec!["notes.txt".to_string()], "nothing written");
}
