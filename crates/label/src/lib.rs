//! Semi-automatic labelling of real images in the browser (the paper's
//! "the candidates are presented as highlighted spots in the image and the
//! user selects which correspond to actual markers").
//!
//! [`LabelServer::start`] prepares the dataset folder ([`setup::prepare`]:
//! `labels.json` is created from bare images when missing), then serves a
//! small page (plain HTML/JS/CSS embedded in the binary, no CDN) and a JSON
//! API ([`api`]) on a local address (127.0.0.1 by default). Every change
//! the page makes is saved to `labels.json` at once, atomically (written to
//! a temporary sibling, then renamed), under one lock, with a per-image
//! revision so two tabs cannot silently undo each other's work; a lock
//! file keeps a second server off the same folder.

pub mod api;
pub mod error;
pub mod setup;

use std::io::Read;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use itertag_filtering::FilterModel;
use itertag_pipeline::{ModelBundle, Pipeline};

pub use api::{Prelabels, Reply, State};
pub use error::{LabelError, Result};

/// The lock file a server keeps in the dataset folder while it runs.
pub const LOCK_FILE: &str = ".itertag-label.lock";

/// What to serve.
#[derive(Debug, Clone)]
pub struct LabelOptions {
    /// The dataset folder (images, with or without `labels.json`).
    pub dataset: PathBuf,
    /// Constellation config, required when `labels.json` does not exist.
    pub config: Option<PathBuf>,
    /// A candidate filter (`itertag train-filter`) for pre-labels.
    pub filter: Option<PathBuf>,
    /// A model bundle (`itertag train`) for pre-labels with ids.
    pub model: Option<PathBuf>,
    /// Address to listen on, e.g. `127.0.0.1:8341` (port 0: any free port).
    pub address: String,
}

/// Removes the lock file when the server ends.
struct FolderLock(PathBuf);

impl FolderLock {
    fn take(root: &Path) -> Result<Self> {
        let path = root.join(LOCK_FILE);
        for _ in 0..2 {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(mut f) => {
                    use std::io::Write;
                    let _ = writeln!(f, "{}", std::process::id());
                    lock_registry().insert(path.clone());
                    return Ok(FolderLock(path));
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let pid = std::fs::read_to_string(&path).unwrap_or_default();
                    let pid = pid.trim();
                    let alive = !pid.is_empty() && Path::new("/proc").join(pid).exists();
                    let ours = pid == std::process::id().to_string();
                    let held_here = lock_registry().contains(&path);
                    if (alive && !ours) || held_here {
                        return Err(LabelError::Usage(format!(
                            "{}: another `itertag label` (pid {pid}) is serving this dataset; use its page, or stop it",
                            path.display()
                        )));
                    }
                    // Left by a server that was killed: take it over.
                    let _ = std::fs::remove_file(&path);
                }
                Err(source) => {
                    return Err(LabelError::Io {
                        path,
                        action: "cannot create the lock file",
                        source,
                    });
                }
            }
        }
        Err(LabelError::Usage(format!(
            "{}: cannot take the lock",
            path.display()
        )))
    }
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
        lock_registry().remove(&self.0);
    }
}

/// Lock files held by this process (a second server in the same process
/// has the same pid, so the pid alone cannot tell).
fn lock_registry() -> std::sync::MutexGuard<'static, std::collections::HashSet<PathBuf>> {
    static HELD: std::sync::OnceLock<std::sync::Mutex<std::collections::HashSet<PathBuf>>> =
        std::sync::OnceLock::new();
    HELD.get_or_init(Default::default)
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A running labelling server.
pub struct LabelServer {
    address: SocketAddr,
    added: usize,
    cleaned: Vec<String>,
    images: usize,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl LabelServer {
    /// Prepares the dataset and starts serving in a background thread.
    pub fn start(options: &LabelOptions) -> Result<Self> {
        let (dataset, added, cleaned) =
            setup::prepare(&options.dataset, options.config.as_deref())?;
        let prelabels = match (&options.model, &options.filter) {
            (Some(_), Some(_)) => {
                return Err(LabelError::Usage(
                    "give --model or --filter, not both (a model bundle holds a filter)".into(),
                ));
            }
            (Some(model), None) => {
                let bundle = ModelBundle::load(model)?;
                bundle.check_constellation(
                    &dataset.constellation,
                    "dataset's",
                    &dataset.labels_path(),
                    model,
                )?;
                Prelabels::Model(Box::new(Pipeline::new(bundle)))
            }
            (None, Some(filter)) => {
                let f = FilterModel::load(filter)?;
                f.check_appearance(dataset.constellation.marker.appearance, filter)?;
                Prelabels::Filter(f)
            }
            (None, None) => Prelabels::None,
        };
        let images = dataset.images.len();
        let lock = FolderLock::take(&dataset.root)?;
        let server = tiny_http::Server::http(&options.address).map_err(|e| LabelError::Listen {
            address: options.address.clone(),
            message: e.to_string(),
        })?;
        let address = server
            .server_addr()
            .to_ip()
            .ok_or_else(|| LabelError::Listen {
                address: options.address.clone(),
                message: "not an IP address".into(),
            })?;
        let state = State::new(dataset, prelabels);
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            let _lock = lock;
            while !flag.load(Ordering::Relaxed) {
                match server.recv_timeout(Duration::from_millis(100)) {
                    Ok(Some(request)) => respond(&state, address, request),
                    Ok(None) => {}
                    Err(_) => break,
                }
            }
        });
        Ok(LabelServer {
            address,
            added,
            cleaned,
            images,
            stop,
            thread: Some(thread),
        })
    }

    /// The address it listens on.
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// The page's URL.
    pub fn url(&self) -> String {
        format!("http://{}/", self.address)
    }

    /// Images in the dataset.
    pub fn images(&self) -> usize {
        self.images
    }

    /// Images found in the folder and added to `labels.json` at start.
    pub fn added(&self) -> usize {
        self.added
    }

    /// Leftovers of an interrupted earlier server (half-written labels)
    /// that were cleaned up at start, one sentence each.
    pub fn cleaned(&self) -> &[String] {
        &self.cleaned
    }

    /// Blocks until the server stops (it stops only with the process).
    pub fn wait(mut self) {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    /// Stops the server and waits for it (the lock file is removed).
    pub fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for LabelServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Whether the request's `Host` names this server by a loopback name or
/// its own address (refusing other names keeps pages from other sites,
/// reached through DNS rebinding, away from the API).
fn host_allowed(request: &tiny_http::Request, address: SocketAddr) -> bool {
    let Some(host) = request
        .headers()
        .iter()
        .find(|h| h.field.equiv("Host"))
        .map(|h| h.value.as_str().to_ascii_lowercase())
    else {
        return true;
    };
    let name = host
        .rsplit_once(':')
        .filter(|(_, port)| port.bytes().all(|b| b.is_ascii_digit()))
        .map_or(host.as_str(), |(name, _)| name);
    matches!(name, "localhost" | "127.0.0.1" | "[::1]") || name == address.ip().to_string()
}

fn respond(state: &State, address: SocketAddr, mut request: tiny_http::Request) {
    let method = request.method().as_str().to_string();
    let url = request.url().to_string();
    let reply = if !host_allowed(&request, address) {
        Reply::error(403, "Host header names another site")
    } else if request
        .body_length()
        .is_some_and(|n| n > api::MAX_BODY_BYTES)
    {
        Reply::error(413, format!("body over {} bytes", api::MAX_BODY_BYTES))
    } else {
        let mut body = Vec::new();
        let limit = api::MAX_BODY_BYTES as u64 + 1;
        match request.as_reader().take(limit).read_to_end(&mut body) {
            Err(e) => Reply::error(400, format!("cannot read the body: {e}")),
            Ok(_) if body.len() > api::MAX_BODY_BYTES => {
                Reply::error(413, format!("body over {} bytes", api::MAX_BODY_BYTES))
            }
            Ok(_) => std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                api::handle(state, &method, &url, &body)
            }))
            .unwrap_or_else(|_| Reply::error(500, "internal error (a bug in itertag)")),
        }
    };
    let mut response = tiny_http::Response::from_data(reply.body).with_status_code(reply.status);
    for (k, v) in [
        ("Content-Type", reply.content_type),
        ("Cache-Control", "no-store"),
        ("X-Content-Type-Options", "nosniff"),
    ] {
        if let Ok(h) = tiny_http::Header::from_bytes(k.as_bytes(), v.as_bytes()) {
            response = response.with_header(h);
        }
    }
    let _ = request.respond(response);
}
