#![allow(dead_code)] // the test and the benchmark use different parts
//! A headless Chromium (Debian's chromium and chromium-driver, which
//! `.ci/install-deps` installs) driven through ChromeDriver's WebDriver HTTP
//! API, with no Node: for the viewer's browser test and latency benchmark.
use serde_json::{json, Value};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::Path;
use std::time::{Duration, Instant};

/// One WebDriver call: `method` `path` with a JSON body; the reply's `value`.
fn webdriver(addr: SocketAddr, method: &str, path: &str, body: Option<Value>) -> Value {
    let v = send(addr, method, path, body);
    assert!(v["value"]["error"].is_null(), "{method} {path}: {v}");
    v["value"].clone()
}

/// The reply to one HTTP request with a JSON body.
fn send(addr: SocketAddr, method: &str, path: &str, body: Option<Value>) -> Value {
    let body = body.map(|b| b.to_string()).unwrap_or_default();
    let mut s = TcpStream::connect(addr).unwrap();
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: localhost\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    // Read the headers, then Content-Length bytes (the driver may keep the
    // connection open).
    let mut reader = std::io::BufReader::new(s);
    let mut length = 0;
    loop {
        let mut line = String::new();
        std::io::BufRead::read_line(&mut reader, &mut line).unwrap();
        if line.trim().is_empty() {
            break;
        }
        if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
            length = v.trim().parse().unwrap();
        }
    }
    let mut reply = vec![0; length];
    reader.read_exact(&mut reply).unwrap();
    let v: Value = serde_json::from_slice(&reply)
        .unwrap_or_else(|e| panic!("{method} {path}: {e}: {}", String::from_utf8_lossy(&reply)));
    v
}

pub fn base64(text: &str) -> Vec<u8> {
    let digit = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        _ => 63,
    };
    let clean: Vec<u8> = text
        .bytes()
        .filter(|&c| c != b'=' && !c.is_ascii_whitespace())
        .collect();
    clean
        .chunks(4)
        .flat_map(|q| {
            let n = q.iter().fold(0u32, |n, &c| (n << 6) | digit(c) as u32) << (6 * (4 - q.len()));
            let bytes = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
            bytes.into_iter().take(q.len() - 1)
        })
        .collect()
}

pub struct Browser {
    driver: std::process::Child,
    addr: SocketAddr,
    session: String,
}

impl Browser {
    /// A headless Chromium with its profile in `profile`.
    pub fn start(profile: &Path) -> Self {
        let port = TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let driver = std::process::Command::new("chromedriver")
            .arg(format!("--port={port}"))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("chromedriver (Debian's chromium-driver; bash .ci/install-deps installs it)");
        let addr: SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
        let start = Instant::now();
        while TcpStream::connect(addr).is_err() {
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "chromedriver did not start"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        let args = [
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--window-size=1000,800",
        ];
        let mut args: Vec<String> = args.iter().map(|a| a.to_string()).collect();
        args.push(format!("--user-data-dir={}", profile.display()));
        let caps = json!({"capabilities": {"alwaysMatch": {"browserName": "chrome",
            "goog:chromeOptions": {"binary": "/usr/bin/chromium", "args": args}}}});
        let v = webdriver(addr, "POST", "/session", Some(caps));
        Self {
            driver,
            addr,
            session: v["sessionId"].as_str().unwrap().to_string(),
        }
    }

    pub fn call(&self, method: &str, path: &str, body: Option<Value>) -> Value {
        webdriver(
            self.addr,
            method,
            &format!("/session/{}{path}", self.session),
            body,
        )
    }

    pub fn script(&self, code: &str) -> Value {
        self.call(
            "POST",
            "/execute/sync",
            Some(json!({"script": code, "args": []})),
        )
    }

    pub fn element(&self, css: &str) -> String {
        let v = self.call(
            "POST",
            "/element",
            Some(json!({"using": "css selector", "value": css})),
        );
        v.as_object()
            .unwrap()
            .values()
            .next()
            .unwrap()
            .as_str()
            .unwrap()
            .to_string()
    }

    /// Waits for a full-resolution frame after the `after`-th shown frame;
    /// returns the count of frames shown.
    pub fn full_frame_after(&self, after: u64) -> u64 {
        let start = Instant::now();
        loop {
            let v = self.script("const f = document.getElementById('frame').dataset; return [Number(f.frames || 0), f.full === 'true'];");
            let (n, full) = (v[0].as_u64().unwrap(), v[1].as_bool().unwrap());
            if n > after && full {
                return n;
            }
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "no full frame after {after}: {v}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// The image element's screenshot, saved as `name`.
    pub fn frame_shot(&self, name: &str, dir: &Path) -> image::RgbImage {
        let element = self.element("#frame");
        let png = base64(
            self.call("GET", &format!("/element/{element}/screenshot"), None)
                .as_str()
                .unwrap(),
        );
        std::fs::write(dir.join(name), &png).unwrap();
        image::load_from_memory(&png).unwrap().to_rgb8()
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        // Ends the session (and its Chromium), then the driver.
        let _ = std::panic::catch_unwind(|| {
            send(
                self.addr,
                "DELETE",
                &format!("/session/{}", self.session),
                None,
            )
        });
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}
