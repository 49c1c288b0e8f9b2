//! A headless Chromium driven through the DevTools protocol over a pipe (`--remote-debugging-pipe`:
//! NUL-terminated JSON on fds 3 and 4, so no WebSocket is needed): load a page, evaluate
//! JavaScript in it, wait for a condition, take a screenshot. Debian's `chromium` is installed
//! with apt-get on first use when missing (then cached on the machine).

use std::io::{BufRead, BufReader, Write};
use std::os::fd::AsRawFd;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

/// The Chromium binary: `$CHROMIUM`, else Debian's, installed if missing.
pub fn chromium() -> PathBuf {
    static PATH: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    PATH.get_or_init(|| {
        if let Some(p) = std::env::var_os("CHROMIUM") {
            return PathBuf::from(p);
        }
        let installed = Path::new("/usr/bin/chromium");
        if !installed.exists() {
            let apt = |args: &[&str]| {
                Command::new("apt-get")
                    .args(args)
                    .env("DEBIAN_FRONTEND", "noninteractive")
                    .stdout(Stdio::null())
                    .status()
                    .is_ok_and(|s| s.success())
            };
            // The package lists may be missing or stale on a fresh machine: update once and retry.
            let ok = apt(&["install", "-y", "-q", "chromium"])
                || (apt(&["update", "-q"]) && apt(&["install", "-y", "-q", "chromium"]));
            assert!(ok && installed.exists(), "installing Debian's chromium with apt-get failed");
        }
        installed.to_path_buf()
    })
    .clone()
}

/// A browser with one page open.
pub struct Browser {
    child: Child,
    to: std::io::PipeWriter,
    from: mpsc::Receiver<Value>,
    next_id: u64,
    session: String,
    pub log: PathBuf,
}

impl Browser {
    /// Starts a headless Chromium (as root: without its sandbox) with a `width` x `height` window
    /// on `url`; its profile and log go into `dir`.
    pub fn open(url: &str, width: u32, height: u32, dir: &Path) -> Browser {
        let (chrome_reads, to) = std::io::pipe().expect("pipe");
        let (from, chrome_writes) = std::io::pipe().expect("pipe");
        let (r, w) = (chrome_reads.as_raw_fd(), chrome_writes.as_raw_fd());
        let log = dir.join("chromium.log");
        let mut command = Command::new(chromium());
        command
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-dev-shm-usage",
                "--no-first-run",
                "--hide-scrollbars",
                "--remote-debugging-pipe",
                &format!("--window-size={width},{height}"),
                &format!("--user-data-dir={}", dir.join("chromium-profile").display()),
                "about:blank",
            ])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).expect("log file"));
        // SAFETY: only async-signal-safe calls (dup2, fcntl) between fork and exec.
        unsafe {
            command.pre_exec(move || {
                // Out of the way first, so that placing one pipe cannot close the other.
                let (r, w) = (libc::fcntl(r, libc::F_DUPFD, 10), libc::fcntl(w, libc::F_DUPFD, 10));
                if r < 0 || w < 0 || libc::dup2(r, 3) < 0 || libc::dup2(w, 4) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = command.spawn().unwrap_or_else(|e| panic!("cannot start chromium: {e}"));
        drop((chrome_reads, chrome_writes));
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut reader = BufReader::new(from);
            let mut message = Vec::new();
            while reader.read_until(0, &mut message).is_ok_and(|n| n > 0) {
                message.pop();
                if let Ok(v) = serde_json::from_slice::<Value>(&message)
                    && tx.send(v).is_err()
                {
                    return;
                }
                message.clear();
            }
        });
        let mut browser = Browser { child, to, from: rx, next_id: 0, session: String::new(), log };
        let target = browser.call("Target.createTarget", json!({"url": url}), false);
        let target_id = target["targetId"].as_str().expect("a target id").to_string();
        let attached = browser.call("Target.attachToTarget", json!({"targetId": target_id, "flatten": true}), false);
        browser.session = attached["sessionId"].as_str().expect("a session id").to_string();
        browser.call("Page.enable", json!({}), true);
        browser.call("Runtime.enable", json!({}), true);
        browser
    }

    /// Sends a command (to the page's session with `page`) and waits for its result.
    pub fn call(&mut self, method: &str, params: Value, page: bool) -> Value {
        self.next_id += 1;
        let id = self.next_id;
        let mut message = json!({"id": id, "method": method, "params": params});
        if page {
            message["sessionId"] = json!(self.session);
        }
        let mut bytes = message.to_string().into_bytes();
        bytes.push(0);
        self.to.write_all(&bytes).expect("chromium takes commands");
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let reply = self.from.recv_timeout(left).unwrap_or_else(|_| {
                panic!(
                    "chromium did not answer {method}; its log:\n{}",
                    std::fs::read_to_string(&self.log).unwrap_or_default()
                )
            });
            if reply["id"] == id {
                assert!(reply["error"].is_null(), "{method}: {}", reply["error"]);
                return reply["result"].clone();
            }
        }
    }

    /// The value of a JavaScript expression in the page (promises awaited).
    pub fn eval(&mut self, expression: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({"expression": expression, "returnByValue": true, "awaitPromise": true}),
            true,
        );
        assert!(r["exceptionDetails"].is_null(), "{expression}: {}", r["exceptionDetails"]);
        r["result"]["value"].clone()
    }

    /// Waits until `expression` is true in the page (an expression that throws, as while the
    /// page loads, is not); panics with `what` and the last value of `show` after `timeout`.
    pub fn wait_for(&mut self, expression: &str, show: &str, timeout: Duration, what: &str) {
        let guarded = |e: &str| format!("(() => {{ try {{ return ({e}); }} catch (e) {{ return String(e); }} }})()");
        let deadline = Instant::now() + timeout;
        while self.eval(&guarded(expression)) != Value::Bool(true) {
            assert!(Instant::now() < deadline, "{what} within {timeout:?}: {}", self.eval(&guarded(show)));
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Sets the viewport's size (CSS pixels).
    pub fn resize(&mut self, width: u32, height: u32) {
        let params = json!({"width": width, "height": height, "deviceScaleFactor": 1, "mobile": false});
        self.call("Emulation.setDeviceMetricsOverride", params, true);
    }

    /// A PNG of the whole page into `path`.
    pub fn screenshot(&mut self, path: &Path) {
        let metrics = self.call("Page.getLayoutMetrics", json!({}), true);
        let size = &metrics["cssContentSize"];
        let clip = json!({"x": 0, "y": 0, "width": size["width"], "height": size["height"], "scale": 1});
        let shot = self.call(
            "Page.captureScreenshot",
            json!({"format": "png", "captureBeyondViewport": true, "clip": clip}),
            true,
        );
        let bytes = decode_base64(shot["data"].as_str().expect("screenshot data"));
        std::fs::write(path, bytes).expect("screenshot written");
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Standard base64 (what DevTools sends images as).
fn decode_base64(text: &str) -> Vec<u8> {
    let value = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let digits: Vec<u8> = text.bytes().filter(|&c| c != b'=' && !c.is_ascii_whitespace()).map(value).collect();
    let mut out = Vec::with_capacity(digits.len() * 3 / 4);
    for chunk in digits.chunks(4) {
        let n = chunk.iter().enumerate().fold(0u32, |n, (i, &d)| n | (d as u32) << (18 - 6 * i));
        out.extend(&n.to_be_bytes()[1..chunk.len()]);
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn base64_decodes() {
        assert_eq!(super::decode_base64("aGVsbG8gd29ybGQ="), b"hello world");
        assert_eq!(super::decode_base64("YQ=="), b"a");
        assert_eq!(super::decode_base64("YWI="), b"ab");
    }
}
