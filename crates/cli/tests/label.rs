//! `itertag label` end to end: the binary on a folder of bare images, a
//! real headless Chromium (driven through chromedriver's WebDriver API)
//! labelling candidates with the keyboard and the mouse, a reload finding
//! the labels saved; then `itertag train` and `itertag detect` on a
//! dataset labelled through the same server.
//!
//! The browser test needs Debian's `chromium` and `chromium-driver`
//! (`scripts/setup` installs them); where they are missing it is skipped
//! with a printed reason.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use itertag_core::Dataset;
use serde_json::{Value, json};

const BIN: &str = env!("CARGO_BIN_EXE_itertag");

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Renders knuckle images, then copies only the images to `bare/images`.
fn bare_images(tmp: &Path, n: usize, train: usize) -> (Dataset, PathBuf) {
    let rendered = tmp.join("rendered");
    let status = Command::new(BIN)
        .args(["synth", "--config"])
        .arg(repo().join("configs/knuckle.json"))
        .arg("--out")
        .arg(&rendered)
        .args(["--images", &n.to_string(), "--train", &train.to_string()])
        .args(["--seed", "31", "--occlusion", "0"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .expect("synth");
    assert!(status.success());
    let truth = Dataset::load(&rendered).expect("rendered");
    let bare = tmp.join("bare");
    std::fs::create_dir_all(bare.join("images")).expect("mkdir");
    for image in &truth.images {
        std::fs::copy(truth.image_path(image), bare.join(&image.file)).expect("copy");
    }
    (truth, bare)
}

/// Kills the child when dropped.
struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `itertag label` on a free port; returns it and its address.
fn start_label(dataset: &Path) -> (Killed, SocketAddr) {
    let mut child = Command::new(BIN)
        .args(["label", "--dataset"])
        .arg(dataset)
        .arg("--config")
        .arg(repo().join("configs/knuckle.json"))
        .args(["--port", "0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("itertag label");
    let stdout = child.stdout.take().expect("stdout");
    let mut line = String::new();
    BufReader::new(stdout)
        .read_line(&mut line)
        .expect("address line");
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap_or_else(|| panic!("no address in {line:?}"));
    let address = url
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .parse()
        .expect("address");
    (Killed(child), address)
}

/// One HTTP/1.1 request; returns status and JSON body. Reads exactly
/// `Content-Length` bytes (chromedriver keeps connections open).
fn http(address: SocketAddr, method: &str, path: &str, body: Option<&Value>) -> (u16, Value) {
    let mut stream = TcpStream::connect(address).expect("connect");
    stream
        .set_read_timeout(Some(Duration::from_secs(60)))
        .expect("timeout");
    let payload = body.map(Value::to_string).unwrap_or_default();
    write!(
        stream,
        "{method} {path} HTTP/1.1\r\nHost: {address}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{payload}",
        payload.len()
    )
    .expect("send");
    let mut reader = BufReader::new(stream);
    let mut status_line = String::new();
    reader.read_line(&mut status_line).expect("status line");
    let code = status_line
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let mut length = None;
    loop {
        let mut line = String::new();
        if reader.read_line(&mut line).expect("header") == 0 || line.trim().is_empty() {
            break;
        }
        if let Some((k, v)) = line.split_once(':') {
            if k.trim().eq_ignore_ascii_case("content-length") {
                length = v.trim().parse::<usize>().ok();
            }
        }
    }
    let mut bytes = Vec::new();
    match length {
        Some(n) => {
            bytes.resize(n, 0);
            reader.read_exact(&mut bytes).expect("body");
        }
        None => {
            reader.read_to_end(&mut bytes).expect("body");
        }
    }
    (code, serde_json::from_slice(&bytes).unwrap_or(Value::Null))
}

/// The candidate index nearest to a point.
fn nearest(candidates: &[Value], x: f64, y: f64) -> (usize, f64) {
    candidates
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let d = (c["x"].as_f64().unwrap_or(f64::MAX) - x)
                .hypot(c["y"].as_f64().unwrap_or(f64::MAX) - y);
            (k, d)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .expect("candidates")
}

#[test]
fn label_a_bare_folder_over_the_api_then_train_and_detect() {
    let tmp = tempfile::tempdir().expect("tmp");
    let (truth, bare) = bare_images(tmp.path(), 16, 12);
    let (server, address) = start_label(&bare);
    let (code, dataset) = http(address, "GET", "/api/dataset", None);
    assert_eq!(code, 200);
    assert_eq!(dataset["images"].as_array().map(Vec::len), Some(16));
    // What a user does on the page: each visible mark's candidate gets its
    // id; the last 4 images go to the test split.
    for (index, label) in truth.images.iter().enumerate() {
        let (code, image) = http(address, "GET", &format!("/api/images/{index}"), None);
        assert_eq!(code, 200);
        let candidates = image["candidates"].as_array().cloned().unwrap_or_default();
        let markers: Vec<Value> = label
            .markers
            .iter()
            .filter(|m| m.visible)
            .filter_map(|m| {
                let t = m.centre_px?;
                let (k, d) = nearest(&candidates, t.x, t.y);
                (d < 3.0)
                    .then(|| json!({"id": m.id, "x": candidates[k]["x"], "y": candidates[k]["y"]}))
            })
            .collect();
        let split = if index < 12 { "train" } else { "test" };
        let (code, saved) = http(
            address,
            "PUT",
            &format!("/api/images/{index}"),
            Some(&json!({"revision": image["revision"], "markers": markers, "split": split})),
        );
        assert_eq!(code, 200, "{saved}");
    }
    drop(server);

    let model = tmp.path().join("model");
    let out = Command::new(BIN)
        .args(["train", "--dataset"])
        .arg(&bare)
        .arg("--out")
        .arg(&model)
        .output()
        .expect("train");
    assert!(
        out.status.success(),
        "train on the labelled dataset: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = Command::new(BIN)
        .args(["detect", "--model"])
        .arg(&model)
        .arg(bare.join("images"))
        .output()
        .expect("detect");
    assert!(out.status.success());
    let identified = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| l.contains("\"status\":\"identified\""))
        .count();
    assert!(identified >= 8, "{identified} of 16 identified");
}

/// A minimal WebDriver client (the W3C protocol is JSON over HTTP).
struct Driver {
    address: SocketAddr,
    session: String,
}

impl Driver {
    fn call(&self, method: &str, path: &str, body: Option<Value>) -> Value {
        let path = format!("/session/{}{path}", self.session);
        let (code, v) = http(self.address, method, &path, body.as_ref());
        assert_eq!(code, 200, "WebDriver {method} {path}: {v}");
        v["value"].clone()
    }

    fn script(&self, script: &str) -> Value {
        self.call(
            "POST",
            "/execute/sync",
            Some(json!({"script": script, "args": []})),
        )
    }

    fn wait_for(&self, script: &str, what: &str) -> Value {
        let start = Instant::now();
        loop {
            let v = self.script(script);
            if !v.is_null() && v != json!(false) {
                return v;
            }
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "timed out waiting for {what}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn keys(&self, text: &str) {
        let active = self.call("GET", "/element/active", None);
        let id = active
            .as_object()
            .and_then(|o| o.values().next())
            .and_then(Value::as_str)
            .expect("active element")
            .to_string();
        self.call(
            "POST",
            &format!("/element/{id}/value"),
            Some(json!({"text": text})),
        );
    }

    fn click(&self, css: &str) {
        let found = self.call(
            "POST",
            "/element",
            Some(json!({"using": "css selector", "value": css})),
        );
        let id = found
            .as_object()
            .and_then(|o| o.values().next())
            .and_then(Value::as_str)
            .unwrap_or_else(|| panic!("no element {css}"))
            .to_string();
        self.call("POST", &format!("/element/{id}/click"), Some(json!({})));
    }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("free port")
}

#[test]
fn label_candidates_in_headless_chromium_and_find_them_after_a_reload() {
    let (chromium, chromedriver) = (
        Path::new("/usr/bin/chromium"),
        Path::new("/usr/bin/chromedriver"),
    );
    if !chromium.exists() || !chromedriver.exists() {
        let why = "/usr/bin/chromium or /usr/bin/chromedriver missing (Debian packages chromium, \
                   chromium-driver; scripts/setup installs them)";
        // On CI the browser is part of the test: a machine without it
        // must not pass as green.
        assert!(
            std::env::var("CI").map_or(true, |v| v.is_empty() || v == "false"),
            "label_candidates_in_headless_chromium: {why}; CI is set, so this fails instead of skipping"
        );
        eprintln!("SKIPPED label_candidates_in_headless_chromium (CI is not set): {why}");
        return;
    }
    let tmp = tempfile::tempdir().expect("tmp");
    let (truth, bare) = bare_images(tmp.path(), 3, 3);
    let (_server, address) = start_label(&bare);

    let port = free_port();
    let driver_process = Killed(
        Command::new(chromedriver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver"),
    );
    let driver_address: SocketAddr = format!("127.0.0.1:{port}").parse().expect("addr");
    let start = Instant::now();
    while TcpStream::connect(driver_address).is_err() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "chromedriver did not start"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let profile = tmp.path().join("chromium-profile");
    let (code, session) = http(
        driver_address,
        "POST",
        "/session",
        Some(&json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": chromium,
                "args": ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                         "--no-first-run", "--disable-background-networking",
                         "--disable-component-update", "--disable-sync",
                         "--window-size=1366,768",
                         format!("--user-data-dir={}", profile.display())],
            },
        }}})),
    );
    assert_eq!(code, 200, "new session: {session}");
    let driver = Driver {
        address: driver_address,
        session: session["value"]["sessionId"]
            .as_str()
            .expect("session id")
            .to_string(),
    };

    let url = format!("http://{address}/");
    driver.call("POST", "/url", Some(json!({ "url": url })));
    driver.wait_for(
        "return window.itertag && window.itertag.image && window.itertag.index === 0",
        "the first image",
    );
    let candidates = driver.script("return window.itertag.image.candidates");
    let candidates = candidates.as_array().expect("candidates").clone();
    let label = &truth.images[0];
    let visible: Vec<_> = label.markers.iter().filter(|m| m.visible).take(2).collect();
    assert_eq!(visible.len(), 2, "two visible marks in the rendered image");
    let mut expected = Vec::new();
    for (key, m) in visible.iter().enumerate() {
        let t = m.centre_px.expect("centre");
        let (k, d) = nearest(&candidates, t.x, t.y);
        assert!(d < 3.0, "mark {} has a candidate", m.id);
        // Choose the id with its number key (ids are 1..5 in config order),
        // then click the candidate.
        let position = truth
            .constellation
            .markers
            .iter()
            .position(|c| c.id == m.id)
            .expect("id");
        driver.script("document.getElementById('viewer').focus()");
        driver.keys(&(position + 1).to_string());
        driver.wait_for(
            &format!("return window.itertag.chosen === {}", m.id),
            "the chosen id",
        );
        driver.click(&format!("circle.cand[data-index=\"{k}\"]"));
        driver.wait_for(
            &format!(
                "return document.getElementById('status').textContent.startsWith('saved ({} marks')",
                key + 1
            ),
            "the save",
        );
        expected.push((
            m.id,
            candidates[k]["x"].as_f64(),
            candidates[k]["y"].as_f64(),
        ));
    }
    // Clicking a marked candidate unmarks it; clicking it again with its id
    // chosen marks it again.
    let (first_id, _, _) = expected[0];
    driver.click(&format!("circle.cand[data-id=\"{first_id}\"]"));
    driver.wait_for(
        "return document.getElementById('status').textContent.startsWith('saved (1 marks')",
        "the unmark",
    );
    let labels = Dataset::load(&bare).expect("labels");
    assert!(
        !labels.images[0].marker(first_id).expect("id").visible,
        "unmarked on disk"
    );
    let (k, _) = nearest(
        &candidates,
        expected[0].1.unwrap_or(0.0),
        expected[0].2.unwrap_or(0.0),
    );
    driver.click(&format!("circle.cand[data-index=\"{k}\"]"));
    driver.wait_for(
        "return document.getElementById('status').textContent.startsWith('saved (2 marks')",
        "the re-mark",
    );

    // Reload: the page shows the saved labels, and labels.json holds them.
    driver.call("POST", "/refresh", Some(json!({})));
    driver.wait_for(
        "return window.itertag && window.itertag.image && window.itertag.image.labelled",
        "the reloaded labelled image",
    );
    for &(id, x, y) in &expected {
        let shown = driver.script(&format!(
            "const p = window.itertag.marks.get({id}); return p ? [p.x, p.y] : null"
        ));
        assert_eq!(shown, json!([x, y]), "mark {id} shown after the reload");
        let n = driver.script(&format!(
            "return document.querySelectorAll('circle.cand.assigned[data-id=\"{id}\"]').length"
        ));
        assert_eq!(n, json!(1), "mark {id} drawn as assigned");
    }
    let saved = Dataset::load(&bare).expect("labels.json");
    let image = &saved.images[0];
    assert!(image.labelled);
    for &(id, x, _) in &expected {
        let m = image.marker(id).expect("id");
        assert!(m.visible);
        assert_eq!(m.centre_px.map(|p| p.x), x);
    }
    assert!(!saved.images[1].labelled, "the next image is untouched");

    // `d` marks the chosen id's mark difficult (seen, centre not sure), on
    // the page and in labels.json.
    let (second_id, _, _) = expected[1];
    let position = truth
        .constellation
        .markers
        .iter()
        .position(|c| c.id == second_id)
        .expect("id");
    driver.script("document.getElementById('viewer').focus()");
    driver.keys(&(position + 1).to_string());
    driver.wait_for(
        &format!("return window.itertag.chosen === {second_id}"),
        "the chosen id",
    );
    driver.keys("d");
    driver.wait_for(
        &format!("return window.itertag.marks.get({second_id}).difficult === true"),
        "the difficult flag on the page",
    );
    let on_disk = (0..50).any(|_| {
        let flagged = Dataset::load(&bare)
            .ok()
            .and_then(|d| d.images[0].marker(second_id).map(|m| m.difficult))
            .unwrap_or(false);
        if !flagged {
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        flagged
    });
    assert!(on_disk, "mark {second_id} saved as difficult");

    // Keyboard navigation: next image.
    driver.script("document.getElementById('viewer').focus()");
    driver.keys("n");
    driver.wait_for("return window.itertag.index === 1", "the next image");
    let _ = http(
        driver_address,
        "DELETE",
        &format!("/session/{}", driver.session),
        None,
    );
    drop(driver_process);
}
