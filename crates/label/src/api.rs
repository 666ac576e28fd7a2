//! The HTTP API, as a pure function from a request to a reply (so it is
//! tested without a socket) over the shared [`State`].
//!
//! | method | path | what |
//! |---|---|---|
//! | GET | `/`, `/app.js`, `/app.css` | the page (embedded in the binary) |
//! | GET | `/api/dataset` | constellation, image list with progress |
//! | GET | `/api/images/{i}` | one image's labels, candidates, pre-labels, revision |
//! | GET | `/api/images/{i}/image.png` | the image as 8-bit greyscale PNG |
//! | PUT | `/api/images/{i}` | save the image's labels (JSON body, see [`put_image`]) |
//!
//! Images are addressed by index only: no request names a path, and an
//! entry of `labels.json` that points outside the dataset folder is
//! refused (403). Bad requests get 4xx with a JSON `{"error": ...}` body.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};

use itertag_candidates::{CandidateDetector, encode_png, read_image};
use itertag_core::{Dataset, GrayImage, ImageLabel, MarkerLabel, ScoredCandidate, Split};
use itertag_filtering::FilterModel;
use itertag_pipeline::{Pipeline, Status};
use serde_json::{Value, json};

/// Largest request body accepted, bytes.
pub const MAX_BODY_BYTES: usize = 256 * 1024;

const INDEX_HTML: &str = include_str!("../assets/index.html");
const APP_JS: &str = include_str!("../assets/app.js");
const APP_CSS: &str = include_str!("../assets/app.css");

/// An HTTP reply.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply {
    /// Status code.
    pub status: u16,
    /// `Content-Type`.
    pub content_type: &'static str,
    /// Body.
    pub body: Vec<u8>,
}

impl Reply {
    fn json(status: u16, value: &Value) -> Self {
        Reply {
            status,
            content_type: "application/json",
            body: value.to_string().into_bytes(),
        }
    }

    /// An error reply with a JSON `{"error": message}` body.
    pub fn error(status: u16, message: impl Into<String>) -> Self {
        Reply::json(status, &json!({ "error": message.into() }))
    }

    fn text(content_type: &'static str, text: &str) -> Self {
        Reply {
            status: 200,
            content_type,
            body: text.as_bytes().to_vec(),
        }
    }
}

/// Where pre-labels come from.
pub enum Prelabels {
    /// None: candidates only.
    None,
    /// A candidate filter: its scores, and its verdicts as suggestions.
    Filter(FilterModel),
    /// A model bundle: the verified pipeline's identified marks as
    /// suggestions with ids.
    Model(Box<Pipeline>),
}

/// What the page needs of one image, computed once and cached.
struct Analysis {
    width: usize,
    height: usize,
    scored: Vec<ScoredCandidate>,
    /// Identified `(id, x, y)` from the model, when one is given.
    identified: Option<Vec<(u32, f64, f64)>>,
    error: Option<String>,
}

struct Labels {
    dataset: Dataset,
    /// Per image, bumped at every save: a tab saving over changes it has
    /// not seen gets 409 instead of silently undoing them.
    revisions: Vec<u64>,
}

/// The server's state, shared by the request threads.
pub struct State {
    root: PathBuf,
    labels: Mutex<Labels>,
    detector: CandidateDetector,
    prelabels: Prelabels,
    cache: Mutex<HashMap<usize, Arc<Analysis>>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic while holding the lock leaves data that is still whole
    // (every change is applied by one assignment), so go on.
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl State {
    /// State over a prepared dataset.
    pub fn new(dataset: Dataset, prelabels: Prelabels) -> Self {
        let detector = match &prelabels {
            Prelabels::Model(p) => {
                CandidateDetector::new(&dataset.constellation, p.bundle().candidates)
            }
            _ => CandidateDetector::new(&dataset.constellation, Default::default()),
        };
        let root = dataset
            .root
            .canonicalize()
            .unwrap_or_else(|_| dataset.root.clone());
        let revisions = vec![0; dataset.images.len()];
        State {
            root,
            labels: Mutex::new(Labels { dataset, revisions }),
            detector,
            prelabels,
            cache: Mutex::new(HashMap::new()),
        }
    }

    /// The dataset folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    fn image_file(&self, index: usize) -> Result<PathBuf, Reply> {
        let labels = lock(&self.labels);
        let Some(image) = labels.dataset.images.get(index) else {
            return Err(Reply::error(404, format!("no image {index}")));
        };
        let path = labels.dataset.image_path(image);
        let canonical = path
            .canonicalize()
            .map_err(|e| Reply::error(404, format!("{}: {e}", image.file)))?;
        if !canonical.starts_with(&self.root) {
            return Err(Reply::error(
                403,
                format!("{}: outside the dataset folder; not served", image.file),
            ));
        }
        Ok(canonical)
    }

    fn analysis(&self, index: usize) -> Result<(Arc<Analysis>, Option<GrayImage>), Reply> {
        if let Some(a) = lock(&self.cache).get(&index) {
            return Ok((a.clone(), None));
        }
        let path = self.image_file(index)?;
        let (analysis, image) = match read_image(&path) {
            Err(e) => (
                Analysis {
                    width: 0,
                    height: 0,
                    scored: Vec::new(),
                    identified: None,
                    error: Some(e.to_string()),
                },
                None,
            ),
            Ok(image) => (self.analyse(&image), Some(image)),
        };
        let analysis = Arc::new(analysis);
        lock(&self.cache).insert(index, analysis.clone());
        Ok((analysis, image))
    }

    fn analyse(&self, image: &GrayImage) -> Analysis {
        let (width, height) = (image.width(), image.height());
        let failed = |e: String| Analysis {
            width,
            height,
            scored: Vec::new(),
            identified: None,
            error: Some(e),
        };
        match &self.prelabels {
            Prelabels::Model(pipeline) => match pipeline.score(image, 0) {
                Err(e) => failed(e),
                Ok((scored, _, _)) => {
                    let cam = &pipeline.bundle().constellation.camera;
                    let identified = if (cam.width as usize, cam.height as usize) == (width, height)
                    {
                        let result = pipeline.result("", &scored, &pipeline.identify(&scored));
                        Some(if result.status == Status::Identified {
                            result.markers.iter().map(|m| (m.id, m.x, m.y)).collect()
                        } else {
                            Vec::new()
                        })
                    } else {
                        None
                    };
                    Analysis {
                        width,
                        height,
                        scored,
                        identified,
                        error: None,
                    }
                }
            },
            other => match self.detector.detect(image) {
                Err(e) => failed(e.to_string()),
                Ok(candidates) => {
                    let scored = match other {
                        Prelabels::Filter(filter) => match filter.score(candidates) {
                            Ok(s) => s,
                            Err(e) => return failed(e.to_string()),
                        },
                        _ => candidates
                            .into_iter()
                            .map(|candidate| ScoredCandidate {
                                candidate,
                                score: f64::NAN,
                                kept: false,
                            })
                            .collect(),
                    };
                    Analysis {
                        width,
                        height,
                        scored,
                        identified: None,
                        error: None,
                    }
                }
            },
        }
    }
}

fn parse_index(segment: &str) -> Option<usize> {
    (!segment.is_empty() && segment.bytes().all(|b| b.is_ascii_digit()))
        .then(|| segment.parse().ok())
        .flatten()
}

/// Answers one request. `path` may carry a query string (ignored).
pub fn handle(state: &State, method: &str, path: &str, body: &[u8]) -> Reply {
    let path = path.split(['?', '#']).next().unwrap_or("");
    let segments: Vec<&str> = path.trim_start_matches('/').split('/').collect();
    let get = method == "GET" || method == "HEAD";
    match (segments.as_slice(), get) {
        ([""] | ["index.html"], true) => Reply::text("text/html; charset=utf-8", INDEX_HTML),
        (["app.js"], true) => Reply::text("text/javascript; charset=utf-8", APP_JS),
        (["app.css"], true) => Reply::text("text/css; charset=utf-8", APP_CSS),
        (["api", "dataset"], true) => get_dataset(state),
        (["api", "images", i], _) => match parse_index(i) {
            None => Reply::error(404, format!("no image {i:?}")),
            Some(i) if get => get_image(state, i),
            Some(i) if method == "PUT" => put_image(state, i, body),
            Some(_) => Reply::error(405, format!("{method} not allowed here; use GET or PUT")),
        },
        (["api", "images", i, "image.png"], true) => match parse_index(i) {
            None => Reply::error(404, format!("no image {i:?}")),
            Some(i) => get_png(state, i),
        },
        ([""] | ["index.html"] | ["app.js"] | ["app.css"] | ["api", "dataset"], false)
        | (["api", "images", _, "image.png"], false) => {
            Reply::error(405, format!("{method} not allowed here; use GET"))
        }
        _ => Reply::error(404, format!("nothing at {path}")),
    }
}

fn marked(image: &ImageLabel) -> usize {
    image.markers.iter().filter(|m| m.visible).count()
}

fn get_dataset(state: &State) -> Reply {
    let labels = lock(&state.labels);
    let d = &labels.dataset;
    let c = &d.constellation;
    let prelabels = match state.prelabels {
        Prelabels::None => Value::Null,
        Prelabels::Filter(_) => json!("filter"),
        Prelabels::Model(_) => json!("model"),
    };
    Reply::json(
        200,
        &json!({
            "root": state.root.display().to_string(),
            "constellation": {
                "name": c.name,
                "appearance": format!("{:?}", c.marker.appearance).to_lowercase(),
                "diameter_mm": c.marker.diameter_mm,
                "markers": c.markers.iter().map(|m| json!({
                    "id": m.id,
                    "x_mm": m.position_mm.x,
                    "y_mm": m.position_mm.y,
                    "z_mm": m.position_mm.z,
                })).collect::<Vec<_>>(),
            },
            "prelabels": prelabels,
            "images": d.images.iter().enumerate().map(|(i, im)| json!({
                "index": i,
                "file": im.file,
                "split": im.split.as_str(),
                "labelled": im.labelled,
                "marked": marked(im),
            })).collect::<Vec<_>>(),
        }),
    )
}

fn image_json(image: &ImageLabel, revision: u64) -> Value {
    json!({
        "file": image.file,
        "split": image.split.as_str(),
        "labelled": image.labelled,
        "revision": revision,
        "markers": image.markers.iter().map(|m| json!({
            "id": m.id,
            "x": m.centre_px.map(|p| p.x),
            "y": m.centre_px.map(|p| p.y),
            "visible": m.visible,
            "difficult": m.difficult,
        })).collect::<Vec<_>>(),
    })
}

fn get_image(state: &State, index: usize) -> Reply {
    let (analysis, _) = match state.analysis(index) {
        Ok(a) => a,
        Err(reply) => return reply,
    };
    let labels = lock(&state.labels);
    let Some(image) = labels.dataset.images.get(index) else {
        return Reply::error(404, format!("no image {index}"));
    };
    let mut v = image_json(image, labels.revisions[index]);
    let finite = |x: f64| x.is_finite().then_some(x);
    let candidates: Vec<Value> = analysis
        .scored
        .iter()
        .map(|s| {
            let c = &s.candidate;
            json!({
                "x": c.centre_px.x,
                "y": c.centre_px.y,
                "r": (c.area_px as f64 / std::f64::consts::PI).sqrt().max(1.0),
                "score": finite(s.score),
                "kept": s.kept,
            })
        })
        .collect();
    let suggestion = match (&state.prelabels, &analysis.identified) {
        (Prelabels::Model(_), Some(marks)) => json!({
            "source": "model",
            "markers": marks.iter().map(|&(id, x, y)| json!({"id": id, "x": x, "y": y}))
                .collect::<Vec<_>>(),
        }),
        (Prelabels::Filter(_), _) => json!({ "source": "filter", "markers": [] }),
        _ => Value::Null,
    };
    if let Some(o) = v.as_object_mut() {
        o.insert("index".into(), json!(index));
        o.insert("count".into(), json!(labels.dataset.images.len()));
        o.insert("width".into(), json!(analysis.width));
        o.insert("height".into(), json!(analysis.height));
        o.insert("candidates".into(), Value::Array(candidates));
        o.insert("suggestion".into(), suggestion);
        o.insert("error".into(), json!(analysis.error));
    }
    Reply::json(200, &v)
}

fn get_png(state: &State, index: usize) -> Reply {
    let path = match state.image_file(index) {
        Ok(p) => p,
        Err(reply) => return reply,
    };
    match read_image(&path).and_then(|img| encode_png(&img)) {
        Ok(bytes) => Reply {
            status: 200,
            content_type: "image/png",
            body: bytes,
        },
        Err(e) => Reply::error(422, e.to_string()),
    }
}

/// `PUT /api/images/{i}` with body
/// `{"revision": R, "markers": [{"id": 1, "x": 301.2, "y": 188.7, "difficult": false}, ...], "split": "train"}`:
/// the listed markers are visible at those centres, every other marker of
/// the constellation is not visible; the image becomes labelled. A
/// marker's optional `difficult` (default false) says its centre cannot be
/// told from the image alone (data contract: within 1.5 px of an occluding
/// edge or of the frame border, or less than 60% of its disc seen). `R` must
/// be the revision the client last read (else 409 with the current labels);
/// `split` is optional. Saved to `labels.json` atomically before the reply.
pub fn put_image(state: &State, index: usize, body: &[u8]) -> Reply {
    if body.len() > MAX_BODY_BYTES {
        return Reply::error(413, format!("body over {MAX_BODY_BYTES} bytes"));
    }
    let value: Value = match serde_json::from_slice(body) {
        Ok(v) => v,
        Err(e) => return Reply::error(400, format!("body: not JSON: {e}")),
    };
    let (analysis, _) = match state.analysis(index) {
        Ok(a) => a,
        Err(reply) => return reply,
    };
    let bad = |m: String| Reply::error(400, m);
    let Some(revision) = value.get("revision").and_then(Value::as_u64) else {
        return bad("field `revision`: expected the revision last read (an integer)".into());
    };
    let split = match split_field(&value) {
        Ok(s) => s,
        Err(reply) => return reply,
    };
    let Some(list) = value.get("markers").and_then(Value::as_array) else {
        return bad("field `markers`: expected an array of {id, x, y}".into());
    };
    let mut labels = lock(&state.labels);
    let ids: BTreeSet<u32> = labels
        .dataset
        .constellation
        .markers
        .iter()
        .map(|m| m.id)
        .collect();
    let given = match marker_fields(list, &ids, &analysis) {
        Ok(g) => g,
        Err(reply) => return reply,
    };
    let current = labels.revisions[index];
    if revision != current {
        let image = &labels.dataset.images[index];
        return Reply::json(
            409,
            &json!({
                "error": format!("image {} changed elsewhere (revision {current}, yours {revision}); reloaded", image.file),
                "current": image_json(image, current),
            }),
        );
    }
    let mut updated = labels.dataset.images[index].clone();
    updated.markers = marker_labels(&labels.dataset.constellation, &given);
    updated.labelled = true;
    if let Some(s) = split {
        updated.split = s;
    }
    let previous = std::mem::replace(&mut labels.dataset.images[index], updated);
    if let Err(e) = labels.dataset.save() {
        labels.dataset.images[index] = previous;
        return Reply::error(500, format!("cannot save: {e}"));
    }
    labels.revisions[index] += 1;
    let image = &labels.dataset.images[index];
    Reply::json(200, &image_json(image, labels.revisions[index]))
}

/// `put_image`'s optional `split`: `"train"`, `"test"` or absent.
fn split_field(value: &Value) -> Result<Option<Split>, Reply> {
    match value.get("split") {
        None | Some(Value::Null) => Ok(None),
        Some(Value::String(s)) if Split::parse(s).is_some() => Ok(Split::parse(s)),
        Some(other) => Err(Reply::error(
            400,
            format!("field `split`: expected \"train\" or \"test\", found {other}"),
        )),
    }
}

/// `put_image`'s `markers`, checked: each an id of the constellation
/// (`ids`), given once, with a centre inside the image (any centre when
/// the image could not be read) and an optional `difficult`.
fn marker_fields(
    list: &[Value],
    ids: &BTreeSet<u32>,
    analysis: &Analysis,
) -> Result<HashMap<u32, (f64, f64, bool)>, Reply> {
    let bad = |m: String| Reply::error(400, m);
    let mut given: HashMap<u32, (f64, f64, bool)> = HashMap::new();
    for (k, m) in list.iter().enumerate() {
        let field = |name: &str| m.get(name);
        let Some(id) = field("id")
            .and_then(Value::as_u64)
            .and_then(|v| u32::try_from(v).ok())
        else {
            return Err(bad(format!(
                "field `markers[{k}].id`: expected a marker id"
            )));
        };
        if !ids.contains(&id) {
            return Err(bad(format!(
                "field `markers[{k}].id`: {id} is not an id of the constellation"
            )));
        }
        let coord = |name: &str, size: usize| {
            field(name).and_then(Value::as_f64).filter(|v| {
                v.is_finite() && (analysis.error.is_some() || (-0.5..size as f64 - 0.5).contains(v))
            })
        };
        let (Some(x), Some(y)) = (coord("x", analysis.width), coord("y", analysis.height)) else {
            return Err(bad(format!(
                "field `markers[{k}]`: expected x and y inside the {}x{} image",
                analysis.width, analysis.height
            )));
        };
        let difficult = match field("difficult") {
            None | Some(Value::Null) => false,
            Some(Value::Bool(b)) => *b,
            Some(other) => {
                return Err(bad(format!(
                    "field `markers[{k}].difficult`: expected true or false, found {other}"
                )));
            }
        };
        if given.insert(id, (x, y, difficult)).is_some() {
            return Err(bad(format!("field `markers[{k}].id`: id {id} given twice")));
        }
    }
    Ok(given)
}

/// Every marker of the constellation: visible at its centre when `given`
/// lists it, not visible otherwise.
fn marker_labels(
    constellation: &itertag_core::Constellation,
    given: &HashMap<u32, (f64, f64, bool)>,
) -> Vec<MarkerLabel> {
    constellation
        .markers
        .iter()
        .map(|m| match given.get(&m.id) {
            Some(&(x, y, difficult)) => MarkerLabel {
                id: m.id,
                centre_px: Some(nalgebra::Point2::new(x, y)),
                visible: true,
                difficult,
            },
            None => MarkerLabel {
                id: m.id,
                centre_px: None,
                visible: false,
                difficult: false,
            },
        })
        .collect()
}
