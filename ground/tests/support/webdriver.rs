//! A minimal W3C WebDriver client over std's TCP (HTTP/1.1, JSON): what the browser test needs
//! of Debian's `chromedriver` (session, navigation, script, pointer actions, alerts, logs,
//! screenshots). Written here rather than pulling fantoccini or thirtyfour and their HTTP/TLS
//! stacks into the build for six endpoints.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

/// The W3C key of an element reference.
const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";

/// One HTTP request to `addr`; the JSON body of the answer (Null if none).
pub fn http_json(addr: SocketAddr, method: &str, path: &str, body: Option<&Value>) -> Value {
    try_http_json(addr, method, path, body).expect("connect")
}

/// [`http_json`], or `None` when nothing listens at `addr` any more.
pub fn try_http_json(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: Option<&Value>,
) -> Option<Value> {
    let text = body.map(Value::to_string).unwrap_or_default();
    let mut stream = TcpStream::connect(addr).ok()?;
    stream
        .set_read_timeout(Some(Duration::from_secs(120)))
        .expect("timeout");
    write!(
        stream,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\
         Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{text}",
        text.len()
    )
    .expect("write");
    // chromedriver keeps the connection open: read the head, then what it says the body is.
    let mut response = Vec::new();
    let mut buf = [0u8; 8192];
    let head_end = loop {
        if let Some(i) = find(&response, b"\r\n\r\n") {
            break i + 4;
        }
        let n = stream.read(&mut buf).expect("read");
        if n == 0 {
            break response.len();
        }
        response.extend_from_slice(&buf[..n]);
    };
    let head = String::from_utf8_lossy(&response[..head_end]).to_ascii_lowercase();
    let length = head
        .lines()
        .find_map(|l| l.strip_prefix("content-length:"))
        .and_then(|v| v.trim().parse::<usize>().ok());
    let chunked = head.contains("transfer-encoding: chunked");
    loop {
        let body = &response[head_end..];
        let done = match length {
            Some(n) => body.len() >= n,
            None if chunked => find(body, b"0\r\n\r\n").is_some(),
            None => false,
        };
        if done {
            break;
        }
        let n = stream.read(&mut buf).expect("read");
        if n == 0 {
            break;
        }
        response.extend_from_slice(&buf[..n]);
    }
    let body = String::from_utf8_lossy(&response[head_end..]).into_owned();
    let body = if chunked { dechunk(&body) } else { body };
    Some(serde_json::from_str(&body).unwrap_or(Value::Null))
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

fn dechunk(mut body: &str) -> String {
    let mut out = String::new();
    while let Some((size, rest)) = body.split_once("\r\n") {
        let n = usize::from_str_radix(size.trim(), 16).unwrap_or(0);
        if n == 0 || rest.len() < n {
            break;
        }
        out.push_str(&rest[..n]);
        body = rest[n..].trim_start_matches("\r\n");
    }
    out
}

/// Makes sure chromedriver and Chromium are there (Debian's `chromium`, `chromium-driver`),
/// installing them with apt-get when they are not.
fn ensure_chromium() {
    let present = |program: &str| {
        Command::new(program)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if present("chromedriver") && present("chromium") {
        return;
    }
    let installed = |args: &[&str]| {
        Command::new("apt-get")
            .args(args)
            .status()
            .is_ok_and(|s| s.success())
    };
    let ok = (installed(&["install", "-y", "chromium", "chromium-driver"])
        || (installed(&["update"])
            && installed(&["install", "-y", "chromium", "chromium-driver"])))
        && present("chromedriver")
        && present("chromium");
    assert!(
        ok,
        "chromium or chromedriver is missing and `apt-get install -y chromium chromium-driver` \
         did not install them"
    );
}

/// A headless Chromium driven through chromedriver; both end when this is dropped.
pub struct Browser {
    addr: SocketAddr,
    session: String,
    driver: Child,
}

impl Browser {
    /// Starts chromedriver and a headless Chromium session, installing both with apt-get (as
    /// root, as CI runs) when they are missing; panics naming what is missing otherwise.
    pub fn start() -> Self {
        ensure_chromium();
        let port = TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("a free port")
            .port();
        let driver = Command::new("chromedriver")
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect(
                "chromedriver is not installed: apt-get install -y chromium chromium-driver \
                 (.ci/run installs them)",
            );
        let addr = SocketAddr::from(([127, 0, 0, 1], port));
        let deadline = Instant::now() + Duration::from_secs(20);
        while TcpStream::connect(addr).is_err() {
            assert!(Instant::now() < deadline, "chromedriver did not start");
            std::thread::sleep(Duration::from_millis(100));
        }
        let caps = json!({ "capabilities": { "alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": "/usr/bin/chromium",
                "args": ["--headless=new", "--no-sandbox", "--disable-gpu",
                         "--disable-dev-shm-usage", "--window-size=1400,1000"],
            },
            "goog:loggingPrefs": { "browser": "ALL" },
        }}});
        let mut driver = driver;
        let answer = try_http_json(addr, "POST", "/session", Some(&caps)).unwrap_or_default();
        let Some(session) = answer["value"]["sessionId"].as_str().map(str::to_string) else {
            // Not left running when the browser cannot start.
            let _ = driver.kill();
            let _ = driver.wait();
            panic!("no WebDriver session: {answer}");
        };
        Self {
            addr,
            session,
            driver,
        }
    }

    fn call(&self, method: &str, path: &str, body: Option<Value>) -> Value {
        let path = format!("/session/{}{path}", self.session);
        let answer = http_json(self.addr, method, &path, body.as_ref());
        if answer["value"].get("error").is_some() {
            panic!("WebDriver {method} {path}: {answer}");
        }
        answer["value"].clone()
    }

    /// Opens `url`.
    pub fn goto(&self, url: &str) {
        self.call("POST", "/url", Some(json!({ "url": url })));
    }

    /// Runs `script` (a function body) in the page and returns its value.
    pub fn run(&self, script: &str) -> Value {
        self.call(
            "POST",
            "/execute/sync",
            Some(json!({ "script": script, "args": [] })),
        )
    }

    /// Polls `script` every 100 ms until it returns something truthy (not null, false, 0 or ""), or
    /// panics after `timeout` naming `what`.
    pub fn wait_for(&self, what: &str, timeout: Duration, script: &str) -> Value {
        let deadline = Instant::now() + timeout;
        loop {
            let v = self.run(script);
            let truthy = !(v.is_null() || v == json!(false) || v == json!(0) || v == json!(""));
            if truthy {
                return v;
            }
            assert!(Instant::now() < deadline, "timed out waiting for {what}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn element(&self, css: &str) -> String {
        let v = self.call(
            "POST",
            "/element",
            Some(json!({ "using": "css selector", "value": css })),
        );
        v[ELEMENT].as_str().expect("element id").to_string()
    }

    /// Clicks at (dx, dy) CSS pixels from the centre of the element `css`, as a mouse would.
    pub fn click_at(&self, css: &str, dx: i64, dy: i64) {
        let id = self.element(css);
        let actions = json!({ "actions": [{
            "type": "pointer", "id": "mouse", "parameters": { "pointerType": "mouse" },
            "actions": [
                { "type": "pointerMove", "duration": 0, "origin": { ELEMENT: id }, "x": dx, "y": dy },
                { "type": "pointerDown", "button": 0 },
                { "type": "pointerUp", "button": 0 },
            ],
        }]});
        self.call("POST", "/actions", Some(actions));
        self.call("DELETE", "/actions", None);
    }

    /// Clicks the element `css`.
    pub fn click(&self, css: &str) {
        let id = self.element(css);
        self.call("POST", &format!("/element/{id}/click"), Some(json!({})));
    }

    /// Accepts the open confirm dialog.
    pub fn accept_alert(&self) {
        self.call("POST", "/alert/accept", Some(json!({})));
    }

    /// The browser's console log since the last call (chromedriver's log endpoint).
    pub fn console_log(&self) -> Vec<Value> {
        let path = format!("/session/{}/se/log", self.session);
        let answer = http_json(
            self.addr,
            "POST",
            &path,
            Some(&json!({ "type": "browser" })),
        );
        answer["value"].as_array().cloned().unwrap_or_default()
    }

    /// A PNG screenshot of the window.
    pub fn screenshot(&self) -> Vec<u8> {
        let v = self.call("GET", "/screenshot", None);
        base64_decode(v.as_str().unwrap_or(""))
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = http_json(
            self.addr,
            "DELETE",
            &format!("/session/{}", self.session),
            None,
        );
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

fn base64_decode(text: &str) -> Vec<u8> {
    let value = |c: u8| match c {
        b'A'..=b'Z' => Some(c - b'A'),
        b'a'..=b'z' => Some(c - b'a' + 26),
        b'0'..=b'9' => Some(c - b'0' + 52),
        b'+' => Some(62),
        b'/' => Some(63),
        _ => None,
    };
    let sextets: Vec<u8> = text.bytes().filter_map(value).collect();
    sextets
        .chunks(4)
        .flat_map(|c| {
            let n = c
                .iter()
                .enumerate()
                .fold(0u32, |acc, (i, &s)| acc | (u32::from(s) << (18 - 6 * i)));
            let bytes = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
            bytes.into_iter().take(c.len().saturating_sub(1))
        })
        .collect()
}
