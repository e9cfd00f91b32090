//! The HTTP side: the page and its two assets, the snapshot, the server-sent event stream, the
//! DEM layers, and the operator's plan and approve requests. Every error is JSON
//! `{"error": "..."}` with a status that says what kind (400 malformed, 404 unknown, 409 refused
//! by the mission's state, 422 a goal the DEM refuses, 401 no token).

use std::convert::Infallible;
use std::sync::{Arc, RwLock};
use std::time::Duration;

use axum::Json;
use axum::Router;
use axum::extract::rejection::JsonRejection;
use axum::extract::{Path, State};
use axum::http::{StatusCode, Uri, header};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use futures_util::Stream;
use station::daemon::{DaemonHandle, Feed, FeedSnapshot, OperatorAction, Sequenced};
use tokio::sync::broadcast;

use crate::auth::{Access, require_token};
use crate::dem::{Layer, LayerGeometry, SeenCells};
use crate::operator::{Desk, OperatorError, ProposedPlan};
use crate::replay::Replay;
use crate::thumbnail::Thumbnails;

/// The page, its script and its style, served from the binary (the page inlines the other two;
/// they are served on their own too, for a developer's tools).
const INDEX_HTML: &str = include_str!("../assets/index.html");
const CONSOLE_JS: &str = include_str!("../assets/console.js");
const CONSOLE_CSS: &str = include_str!("../assets/console.css");
/// Console events buffered per subscriber.
const CONSOLE_EVENT_CAPACITY: usize = 256;
/// Keep-alive comment period of the event stream.
const KEEP_ALIVE: Duration = Duration::from_secs(10);

/// The DEM layers by name.
pub const LAYER_NAMES: [&str; 3] = ["hillshade", "sigma", "cost"];

/// What the console itself announces beside the station's feed.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "type")]
#[non_exhaustive]
pub enum ConsoleEvent {
    /// A DEM layer changed: fetch `/api/layer/NAME?v=VERSION`.
    Layer {
        /// hillshade, sigma or cost.
        name: &'static str,
        /// Its version.
        version: u64,
        /// Where it lies.
        geometry: LayerGeometry,
    },
    /// A plan was proposed (it replaces any older one).
    Plan(ProposedPlan),
    /// A plan was approved and handed to the mission.
    Approved {
        /// Its id.
        plan_id: u64,
    },
    /// An operator request was refused.
    Refused {
        /// "plan" or "approve".
        action: &'static str,
        /// Why.
        error: String,
    },
}

/// Live (a daemon) or replay (an archive).
pub enum Source {
    /// The daemon's feed; operator actions go into its archive.
    Live(DaemonHandle),
    /// A past mission, read-only.
    Replay(Box<Replay>),
}

/// The console's shared state.
pub struct ConsoleState {
    source: Source,
    thumbnails: Option<Thumbnails>,
    events: broadcast::Sender<ConsoleEvent>,
    layers: RwLock<[Option<Layer>; 3]>,
    seen: RwLock<Option<SeenCells>>,
    desk: Desk,
}

/// The page's picture of the console at one moment.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ConsoleSnapshot {
    /// "live" or "replay".
    pub mode: &'static str,
    /// The station's feed.
    pub feed: FeedSnapshot,
    /// The layers present (name, version, geometry).
    pub layers: Vec<(&'static str, u64, LayerGeometry)>,
    /// The newest proposal and whether it was approved.
    pub plan: Option<(ProposedPlan, bool)>,
    /// Whether goals can be planned here.
    pub can_plan: bool,
    /// The replay's timeline (replay only).
    pub timeline: Option<crate::replay::Timeline>,
}

impl ConsoleState {
    /// A console over `source`, planning through `desk`, with thumbnails from the archive in
    /// `archive_dir` when given.
    pub fn new(source: Source, desk: Desk, archive_dir: Option<&std::path::Path>) -> Self {
        Self {
            source,
            thumbnails: archive_dir.map(Thumbnails::new),
            events: broadcast::channel(CONSOLE_EVENT_CAPACITY).0,
            layers: RwLock::new([None, None, None]),
            seen: RwLock::new(None),
            desk,
        }
    }

    fn feed(&self) -> Option<&Feed> {
        match &self.source {
            Source::Live(handle) => Some(handle.feed()),
            Source::Replay(_) => None,
        }
    }

    /// Replaces layer `name` with `png` on `geometry`; the page fetches it once.
    pub fn set_layer(&self, name: &'static str, geometry: LayerGeometry, png: Vec<u8>) {
        let Some(slot) = LAYER_NAMES.iter().position(|n| *n == name) else {
            return;
        };
        let version = {
            let mut layers = self.layers.write().unwrap_or_else(|e| e.into_inner());
            let version = layers[slot].as_ref().map_or(1, |l| l.version + 1);
            layers[slot] = Some(Layer {
                geometry,
                png,
                version,
            });
            version
        };
        let _ = self.events.send(ConsoleEvent::Layer {
            name,
            version,
            geometry,
        });
    }

    /// Sets the cells goals are checked against.
    pub fn set_seen(&self, seen: SeenCells) {
        *self.seen.write().unwrap_or_else(|e| e.into_inner()) = Some(seen);
    }

    fn snapshot_with(&self, feed: FeedSnapshot) -> ConsoleSnapshot {
        let layers = self.layers.read().unwrap_or_else(|e| e.into_inner());
        let layers = LAYER_NAMES
            .iter()
            .zip(layers.iter())
            .filter_map(|(n, l)| l.as_ref().map(|l| (*n, l.version, l.geometry)))
            .collect();
        let (mode, timeline) = match &self.source {
            Source::Live(_) => ("live", None),
            Source::Replay(r) => ("replay", Some(r.timeline.clone())),
        };
        ConsoleSnapshot {
            mode,
            feed,
            layers,
            plan: self.desk.current(),
            can_plan: matches!(self.source, Source::Live(_)),
            timeline,
        }
    }

    fn snapshot(&self) -> ConsoleSnapshot {
        let feed = match &self.source {
            Source::Live(handle) => handle.feed().snapshot(),
            Source::Replay(r) => r.snapshot.clone(),
        };
        self.snapshot_with(feed)
    }

    async fn record(&self, action: &str, details: serde_json::Value) {
        tracing::info!(action, %details, "operator action");
        if let Source::Live(handle) = &self.source {
            let record = OperatorAction {
                action: action.into(),
                details,
            };
            if let Err(error) = handle.record_operator_action(record).await {
                tracing::warn!(%error, "operator action not archived");
            }
        }
    }
}

/// The router of a console on `state`, guarded by `access`.
pub fn router(state: Arc<ConsoleState>, access: Access) -> Router {
    Router::new()
        .route("/", get(index))
        .route("/console.js", get(script))
        .route("/console.css", get(style))
        .route("/api/snapshot", get(snapshot))
        .route("/api/events", get(events))
        .route("/api/layer/{name}", get(layer))
        .route("/api/image/{id}/thumbnail", get(thumbnail))
        .route("/api/plan", post(plan))
        .route("/api/approve", post(approve))
        .fallback(unknown)
        .with_state(state)
        .layer(axum::middleware::from_fn_with_state(access, require_token))
}

fn error(status: StatusCode, message: impl Into<String>) -> Response {
    (status, Json(serde_json::json!({ "error": message.into() }))).into_response()
}

/// The page with its style and script inlined: one request before the first paint.
fn page() -> &'static str {
    static PAGE: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    PAGE.get_or_init(|| {
        INDEX_HTML
            .replace(
                r#"<link rel="stylesheet" href="console.css">"#,
                &format!("<style>\n{CONSOLE_CSS}</style>"),
            )
            .replace(
                r#"<script src="console.js"></script>"#,
                &format!("<script>\n{CONSOLE_JS}</script>"),
            )
    })
}

async fn index() -> Response {
    ([(header::CONTENT_TYPE, "text/html; charset=utf-8")], page()).into_response()
}

async fn script() -> Response {
    (
        [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
        CONSOLE_JS,
    )
        .into_response()
}

async fn style() -> Response {
    (
        [(header::CONTENT_TYPE, "text/css; charset=utf-8")],
        CONSOLE_CSS,
    )
        .into_response()
}

async fn unknown(uri: Uri) -> Response {
    tracing::debug!(path = uri.path(), "unknown console path");
    error(
        StatusCode::NOT_FOUND,
        format!("unknown path {}", uri.path()),
    )
}

async fn snapshot(State(state): State<Arc<ConsoleState>>) -> Response {
    Json(state.snapshot()).into_response()
}

async fn layer(State(state): State<Arc<ConsoleState>>, Path(name): Path<String>) -> Response {
    let Some(slot) = LAYER_NAMES.iter().position(|n| *n == name) else {
        return error(
            StatusCode::NOT_FOUND,
            format!("unknown layer {name:?}: expected one of {LAYER_NAMES:?}"),
        );
    };
    let layers = state.layers.read().unwrap_or_else(|e| e.into_inner());
    match &layers[slot] {
        Some(l) => (
            [
                (header::CONTENT_TYPE, "image/png"),
                // The page asks with ?v=VERSION: a version never changes.
                (header::CACHE_CONTROL, "max-age=86400, immutable"),
            ],
            l.png.clone(),
        )
            .into_response(),
        None => error(StatusCode::NOT_FOUND, format!("layer {name} not built yet")),
    }
}

async fn thumbnail(State(state): State<Arc<ConsoleState>>, Path(id): Path<String>) -> Response {
    let Ok(image_id) = id.parse::<u32>() else {
        return error(
            StatusCode::BAD_REQUEST,
            format!("image id {id:?} is not a number"),
        );
    };
    let worker = state.clone();
    let made = tokio::task::spawn_blocking(move || match &worker.thumbnails {
        Some(t) => t.get(image_id),
        None => Err("this console has no archive to read images from".into()),
    })
    .await
    .unwrap_or_else(|_| Err("thumbnail worker stopped".into()));
    match made {
        Ok(png) => (
            [
                (header::CONTENT_TYPE, "image/png"),
                (header::CACHE_CONTROL, "max-age=86400, immutable"),
            ],
            png,
        )
            .into_response(),
        Err(why) => error(StatusCode::NOT_FOUND, why),
    }
}

/// A goal in S, metres.
#[derive(Debug, serde::Deserialize)]
pub struct GoalRequest {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
}

/// An approval.
#[derive(Debug, serde::Deserialize)]
pub struct ApproveRequest {
    /// The proposal approved.
    pub plan_id: u64,
}

fn refusal_status(e: &OperatorError) -> StatusCode {
    match e {
        OperatorError::Goal(_) => StatusCode::UNPROCESSABLE_ENTITY,
        OperatorError::UnknownPlan(_) => StatusCode::NOT_FOUND,
        _ => StatusCode::CONFLICT,
    }
}

fn malformed(rejection: &JsonRejection) -> Response {
    error(
        StatusCode::BAD_REQUEST,
        format!("malformed request: {}", rejection.body_text()),
    )
}

async fn plan(
    State(state): State<Arc<ConsoleState>>,
    body: Result<Json<GoalRequest>, JsonRejection>,
) -> Response {
    let goal = match body {
        Ok(Json(g)) => [g.x, g.y],
        Err(rejection) => {
            state
                .record(
                    "refused",
                    serde_json::json!({ "request": "plan", "error": rejection.body_text() }),
                )
                .await;
            return malformed(&rejection);
        }
    };
    let worker = state.clone();
    let result = tokio::task::spawn_blocking(move || {
        let seen = worker.seen.read().unwrap_or_else(|e| e.into_inner());
        worker.desk.plan(goal, seen.as_ref())
    })
    .await
    .unwrap_or_else(|_| Err(OperatorError::NoPath("the planner stopped".into())));
    match result {
        Ok(plan) => {
            state
                .record(
                    "plan",
                    serde_json::json!({ "plan_id": plan.plan_id, "goal": goal, "cost": plan.cost, "length_m": plan.length_m }),
                )
                .await;
            let _ = state.events.send(ConsoleEvent::Plan(plan.clone()));
            Json(plan).into_response()
        }
        Err(e) => refused(&state, "plan", serde_json::json!({ "goal": goal }), e).await,
    }
}

async fn refused(
    state: &ConsoleState,
    action: &'static str,
    request: serde_json::Value,
    e: OperatorError,
) -> Response {
    let message = e.to_string();
    state
        .record(
            "refused",
            serde_json::json!({ "request": action, "details": request, "error": message }),
        )
        .await;
    let _ = state.events.send(ConsoleEvent::Refused {
        action,
        error: message.clone(),
    });
    error(refusal_status(&e), message)
}

async fn approve(
    State(state): State<Arc<ConsoleState>>,
    body: Result<Json<ApproveRequest>, JsonRejection>,
) -> Response {
    let plan_id = match body {
        Ok(Json(a)) => a.plan_id,
        Err(rejection) => return malformed(&rejection),
    };
    let worker = state.clone();
    let result = tokio::task::spawn_blocking(move || worker.desk.approve(plan_id))
        .await
        .unwrap_or_else(|_| Err(OperatorError::Refused("the mission stopped".into())));
    match result {
        Ok(plan) => {
            state
                .record("approve", serde_json::json!({ "plan_id": plan.plan_id }))
                .await;
            let _ = state.events.send(ConsoleEvent::Approved {
                plan_id: plan.plan_id,
            });
            Json(serde_json::json!({ "approved": plan.plan_id })).into_response()
        }
        Err(e) => {
            refused(
                &state,
                "approve",
                serde_json::json!({ "plan_id": plan_id }),
                e,
            )
            .await
        }
    }
}

fn sse_json(name: &str, value: &impl serde::Serialize) -> SseEvent {
    SseEvent::default()
        .event(name)
        .data(serde_json::to_string(value).unwrap_or_else(|_| "null".into()))
}

struct Subscriber {
    state: Arc<ConsoleState>,
    feed: Option<broadcast::Receiver<Sequenced>>,
    console: broadcast::Receiver<ConsoleEvent>,
    first: Option<SseEvent>,
}

impl Subscriber {
    /// A fresh snapshot and receivers (on connect, and after a lag).
    fn resync(&mut self) -> SseEvent {
        self.console = self.state.events.subscribe();
        let feed = match self.state.feed() {
            Some(feed) => {
                let (snapshot, rx) = feed.subscribe();
                self.feed = Some(rx);
                snapshot
            }
            None => self.state.snapshot().feed,
        };
        sse_json("snapshot", &self.state.snapshot_with(feed))
    }
}

async fn next_event(mut s: Subscriber) -> Option<(Result<SseEvent, Infallible>, Subscriber)> {
    if let Some(first) = s.first.take() {
        return Some((Ok(first), s));
    }
    let event = loop {
        let feed = async {
            match s.feed.as_mut() {
                Some(rx) => rx.recv().await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            got = feed => match got {
                Ok(e) => break sse_json("station", &e),
                Err(broadcast::error::RecvError::Lagged(missed)) => {
                    tracing::debug!(missed, "console subscriber lagged: resync from a snapshot");
                    break s.resync();
                }
                Err(broadcast::error::RecvError::Closed) => s.feed = None,
            },
            got = s.console.recv() => match got {
                Ok(e) => break sse_json("console", &e),
                Err(broadcast::error::RecvError::Lagged(_)) => break s.resync(),
                Err(broadcast::error::RecvError::Closed) => return None,
            },
        }
    };
    Some((Ok(event), s))
}

async fn events(
    State(state): State<Arc<ConsoleState>>,
) -> Sse<impl Stream<Item = Result<SseEvent, Infallible>>> {
    let mut stream = Subscriber {
        console: state.events.subscribe(),
        state,
        feed: None,
        first: None,
    };
    stream.first = Some(stream.resync());
    Sse::new(futures_util::stream::unfold(stream, next_event))
        .keep_alive(KeepAlive::new().interval(KEEP_ALIVE))
}
