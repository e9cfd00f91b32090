//! The console over plain HTTP (no browser): bad input of every kind gets a clear error naming
//! what is wrong, changes nothing and sends nothing to the lander; the token guards a
//! non-loopback address; operator actions are archived with their time.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use formats::dem_raster::{ElevationMap, GridGeometry};
use operator_console::{Console, Planner, ProposedPlan, Source};
use station::archive::{Archive, ArchiveTable};
use station::daemon::{GroundStation, LinkSpec, StationConfig};

/// A planner that plans a straight line and counts approvals (what would be uplinked).
struct Straight(Arc<AtomicUsize>);

impl Planner for Straight {
    fn plan(&self, plan_id: u64, goal: [f64; 2]) -> Result<ProposedPlan, String> {
        Ok(ProposedPlan {
            plan_id,
            goal,
            start: [0.0; 3],
            poses: vec![[0.0, 0.0, 0.0], [goal[0], goal[1], 0.0]],
            cost: 1.0,
            length_m: goal[0].hypot(goal[1]),
            max_tilt_deg: 0.0,
        })
    }
    fn approve(&self, _: &ProposedPlan) -> Result<(), String> {
        self.0.fetch_add(1, Ordering::SeqCst);
        Ok(())
    }
}

struct Fixture {
    runtime: tokio::runtime::Runtime,
    console: Option<Console>,
    approvals: Arc<AtomicUsize>,
    dir: tempfile::TempDir,
}

/// A console on a daemon whose link never comes up (nothing can reach a lander), over a 4 m
/// DEM of 0.5 m cells with one unseen cell at (-0.25, 0.25).
fn fixture(addr: &str) -> Fixture {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut key = [0u8; protocol::KEY_LEN];
    rand::RngCore::fill_bytes(&mut rand::rngs::OsRng, &mut key);
    let archive = Archive::open(dir.path()).unwrap();
    let started = Instant::now();
    let station = GroundStation::new(
        archive,
        protocol::AuthKey::new(key),
        StationConfig::default(),
        started.elapsed(),
    )
    .unwrap();
    let handle = {
        let _guard = runtime.enter();
        // Port 1 refuses: the daemon keeps retrying and nothing is ever written to a link.
        station::daemon::spawn(LinkSpec::Tcp("127.0.0.1:1".into()), station, started).0
    };
    let approvals = Arc::new(AtomicUsize::new(0));
    let console = Console::start(
        runtime.handle(),
        addr.parse().unwrap(),
        Source::Live(handle),
        Some(Box::new(Straight(approvals.clone()))),
        Some(dir.path()),
    )
    .unwrap();
    let grid = GridGeometry::new(-2.0, -2.0, 0.5, 8, 8).unwrap();
    let mut heights = vec![0.0f32; 64];
    // Column 3, row 3: x in -0.5..0, y in 0..0.5.
    heights[3 * 8 + 3] = f32::NAN;
    console.set_dem(&ElevationMap::new(grid, heights).unwrap());
    Fixture {
        runtime,
        console: Some(console),
        approvals,
        dir,
    }
}

impl Fixture {
    fn addr(&self) -> SocketAddr {
        let a = self.console.as_ref().unwrap().addr();
        SocketAddr::from(([127, 0, 0, 1], a.port()))
    }
}

/// One HTTP/1.1 request; returns the status and the body.
fn request(
    addr: SocketAddr,
    method: &str,
    path: &str,
    headers: &[&str],
    body: &str,
) -> (u16, String) {
    let mut stream = TcpStream::connect(addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let mut head = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Length: {}\r\n",
        body.len()
    );
    for h in headers {
        head.push_str(h);
        head.push_str("\r\n");
    }
    head.push_str("\r\n");
    stream.write_all(head.as_bytes()).unwrap();
    stream.write_all(body.as_bytes()).unwrap();
    let mut response = Vec::new();
    stream.read_to_end(&mut response).unwrap();
    let text = String::from_utf8_lossy(&response).into_owned();
    let status = text
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let body = text
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_string())
        .unwrap_or_default();
    (status, body)
}

const JSON: &str = "Content-Type: application/json";

/// A request (method, path, headers, body) and what it must get (status, a phrase of the error).
type Case<'a> = (&'a str, &'a str, &'a [&'a str], &'a str, u16, &'a str);

fn post(addr: SocketAddr, path: &str, body: &str) -> (u16, String) {
    request(addr, "POST", path, &[JSON], body)
}

fn plan_id(body: &str) -> u64 {
    let v: serde_json::Value = serde_json::from_str(body).unwrap();
    v["plan_id"].as_u64().unwrap()
}

#[test]
fn bad_requests_get_errors_that_name_what_is_wrong_and_change_nothing() {
    let f = fixture("127.0.0.1:0");
    let addr = f.addr();
    let cases: [Case<'_>; 8] = [
        (
            "POST",
            "/api/plan",
            &[JSON],
            "{x:",
            400,
            "malformed request",
        ),
        (
            "POST",
            "/api/plan",
            &[JSON],
            r#"{"x":"far","y":0}"#,
            400,
            "malformed request",
        ),
        (
            "POST",
            "/api/plan",
            &[],
            r#"{"x":1,"y":0}"#,
            400,
            "Content-Type",
        ),
        // JSON has no NaN or infinity: a number out of range is malformed, named as such.
        (
            "POST",
            "/api/plan",
            &[JSON],
            r#"{"x":1e999,"y":0}"#,
            400,
            "number out of range",
        ),
        (
            "POST",
            "/api/plan",
            &[JSON],
            r#"{"x":5.0,"y":0.5}"#,
            422,
            "off the DEM",
        ),
        (
            "POST",
            "/api/plan",
            &[JSON],
            r#"{"x":-0.25,"y":0.25}"#,
            422,
            "unseen DEM cell",
        ),
        (
            "GET",
            "/api/no-such-thing",
            &[],
            "",
            404,
            "unknown path /api/no-such-thing",
        ),
        ("GET", "/api/layer/elevation", &[], "", 404, "unknown layer"),
    ];
    for (method, path, headers, body, status, says) in cases {
        let (got, text) = request(addr, method, path, headers, body);
        assert_eq!(got, status, "{method} {path} {body}: {text}");
        assert!(text.contains(says), "{method} {path} {body}: {text}");
    }
    let (status, text) = post(addr, "/api/approve", r#"{"plan_id":1}"#);
    assert_eq!(
        (status, text.contains("no plan has been proposed")),
        (404, true),
        "{text}"
    );
    // Nothing was planned, approved or sent.
    let (_, snapshot) = request(addr, "GET", "/api/snapshot", &[], "");
    let v: serde_json::Value = serde_json::from_str(&snapshot).unwrap();
    assert!(v["plan"].is_null(), "{snapshot}");
    assert_eq!(v["feed"]["commands"].as_array().map(Vec::len), Some(0));
    assert_eq!(f.approvals.load(Ordering::SeqCst), 0);
    let archive = Archive::open(f.dir.path()).unwrap();
    assert_eq!(archive.count(ArchiveTable::Commands).unwrap(), 0);
    assert_eq!(archive.count(ArchiveTable::Packets).unwrap(), 0);
    drop(f.runtime);
}

#[test]
fn a_stale_or_repeated_approval_is_refused_and_only_the_newest_plan_is_uplinked() {
    let f = fixture("127.0.0.1:0");
    let addr = f.addr();
    let (s1, first) = post(addr, "/api/plan", r#"{"x":1.0,"y":0.0}"#);
    let (s2, second) = post(addr, "/api/plan", r#"{"x":1.0,"y":1.0}"#);
    assert_eq!((s1, s2), (200, 200), "{first} {second}");
    let (a, b) = (plan_id(&first), plan_id(&second));
    assert!(b > a);
    let (status, text) = post(addr, "/api/approve", &format!(r#"{{"plan_id":{a}}}"#));
    assert_eq!(status, 409, "{text}");
    assert!(
        text.contains(&format!("plan {a} is stale: plan {b} replaced it")),
        "{text}"
    );
    assert_eq!(f.approvals.load(Ordering::SeqCst), 0);
    let (status, text) = post(addr, "/api/approve", &format!(r#"{{"plan_id":{b}}}"#));
    assert_eq!(status, 200, "{text}");
    let (status, text) = post(addr, "/api/approve", &format!(r#"{{"plan_id":{b}}}"#));
    assert_eq!(status, 409, "{text}");
    assert!(text.contains("approved already"), "{text}");
    assert_eq!(f.approvals.load(Ordering::SeqCst), 1);
    // Every action, refusals included, is in the archive with its wall-clock time.
    let archive = Archive::open(f.dir.path()).unwrap();
    let actions: Vec<serde_json::Value> = archive
        .events()
        .unwrap()
        .into_iter()
        .filter(|e| e.2 == "OperatorAction")
        .map(|e| serde_json::from_str(&e.3).unwrap())
        .collect();
    let names: Vec<&str> = actions
        .iter()
        .filter_map(|a| a["action"].as_str())
        .collect();
    assert_eq!(names, ["plan", "plan", "refused", "approve", "refused"]);
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64();
    for a in &actions {
        let t = a["unix_time_s"].as_f64().unwrap();
        assert!((now - t).abs() < 60.0, "{a}");
    }
}

#[test]
fn a_non_loopback_console_refuses_requests_without_its_token() {
    let f = fixture("0.0.0.0:0");
    let addr = f.addr();
    let token = f.console.as_ref().unwrap().token().unwrap().to_string();
    assert_eq!(token.len(), 64);
    for path in ["/", "/api/snapshot", "/api/events", "/no-such-path"] {
        let (status, text) = request(addr, "GET", path, &[], "");
        assert_eq!(status, 401, "{path}: {text}");
        assert!(text.contains("token"), "{text}");
    }
    let (status, _) = request(addr, "GET", "/?token=0000", &[], "");
    assert_eq!(status, 401);
    let (status, _) = post(addr, "/api/plan", r#"{"x":1.0,"y":0.0}"#);
    assert_eq!(status, 401);
    assert_eq!(f.approvals.load(Ordering::SeqCst), 0);
    let (status, page) = request(addr, "GET", &format!("/?token={token}"), &[], "");
    assert_eq!(status, 200);
    assert!(page.contains("ROBUST operator's console"));
    // Style and script inlined: one request before the first paint.
    assert!(page.contains("window.consoleErrors") && page.contains("<style>"));
    let bearer = format!("Authorization: Bearer {token}");
    let (status, _) = request(addr, "GET", "/api/snapshot", &[&bearer], "");
    assert_eq!(status, 200);
}

/// DNS rebinding: a page elsewhere whose name was rebound to 127.0.0.1 reaches the loopback
/// console with its own name in `Host`; it is refused, and nothing is planned or approved.
#[test]
fn a_loopback_console_refuses_requests_for_another_host_name() {
    let f = fixture("127.0.0.1:0");
    let addr = f.addr();
    for (method, path, body) in [
        ("GET", "/api/snapshot", ""),
        ("POST", "/api/plan", r#"{"x":1.0,"y":0.0}"#),
        ("POST", "/api/approve", r#"{"plan_id":1}"#),
    ] {
        let mut stream = TcpStream::connect(addr).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        write!(
            stream,
            "{method} {path} HTTP/1.1\r\nHost: rebound.example:{}\r\nConnection: close\r\n\
             {JSON}\r\nContent-Length: {}\r\n\r\n{body}",
            addr.port(),
            body.len()
        )
        .unwrap();
        let mut response = String::new();
        stream.read_to_string(&mut response).unwrap();
        assert!(response.starts_with("HTTP/1.1 403"), "{path}: {response}");
    }
    assert_eq!(f.approvals.load(Ordering::SeqCst), 0);
    let (status, _) = request(addr, "GET", "/api/snapshot", &[], "");
    assert_eq!(status, 200, "its own name still passes");
}

#[test]
fn the_event_stream_opens_with_a_snapshot_and_survives_a_client_that_disconnects() {
    let f = fixture("127.0.0.1:0");
    let addr = f.addr();
    let mut stream = TcpStream::connect(addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    write!(stream, "GET /api/events HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
    let mut seen = String::new();
    let mut buf = [0u8; 4096];
    let deadline = Instant::now() + Duration::from_secs(10);
    while !seen.contains("event: snapshot") && Instant::now() < deadline {
        let n = stream.read(&mut buf).unwrap();
        seen.push_str(&String::from_utf8_lossy(&buf[..n]));
    }
    assert!(seen.contains("text/event-stream"), "{seen}");
    assert!(seen.contains("event: snapshot"), "{seen}");
    assert!(seen.contains(r#""layers":[["hillshade",1"#), "{seen}");
    // A plan shows on the stream as a console event.
    let (status, _) = post(addr, "/api/plan", r#"{"x":1.0,"y":0.0}"#);
    assert_eq!(status, 200);
    while !seen.contains("event: console") && Instant::now() < deadline {
        let n = stream.read(&mut buf).unwrap();
        seen.push_str(&String::from_utf8_lossy(&buf[..n]));
    }
    assert!(seen.contains(r#""type":"Plan""#), "{seen}");
    // The browser goes away mid-stream; the console goes on serving.
    drop(stream);
    let (status, _) = request(addr, "GET", "/api/snapshot", &[], "");
    assert_eq!(status, 200);
}
