//! The live dashboard for real: a router, workers, coordinators and `coordinator dashboard` as
//! processes, and a headless Chromium reading the page's DOM while the runs go on. The runs'
//! fronts are compared with direct runs of the same seeds: watching changes nothing.

use std::io::{Read, Write};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use end_to_end::browser::Browser;
use end_to_end::*;

const LONG: Duration = Duration::from_secs(120);

fn owned(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// A GET on the dashboard with a Host header; (status code, body).
fn http_get(port: u16, path: &str, host: &str) -> (u16, String) {
    http(port, "GET", path, host)
}

fn http(port: u16, method: &str, path: &str, host: &str) -> (u16, String) {
    let mut stream = std::net::TcpStream::connect(("127.0.0.1", port)).expect("the dashboard accepts");
    stream.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(stream, "{method} {path} HTTP/1.1\r\nHost: {host}\r\nContent-Length: 0\r\nConnection: close\r\n\r\n")
        .unwrap();
    let mut text = String::new();
    stream.read_to_string(&mut text).unwrap();
    let code = text.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    let body = text.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default();
    (code, body)
}

fn run_id(out: &Path) -> String {
    front_json(out)["transport"]["run"].as_str().expect("a bus run writes its id").to_string()
}

/// The names of the workers in run `run`'s table on the page.
fn workers_js(run: &str) -> String {
    format!(
        "[...document.querySelectorAll('table.workers[data-run=\"{run}\"] tr[data-worker]')].map(r => r.dataset.worker)"
    )
}

#[test]
fn a_browser_sees_live_runs_their_workers_and_fronts() {
    let dir = scratch("dashboard");
    let port = free_port();
    let _router = router(port, &dir, "router");
    let http_port = free_port();
    let listen = format!("127.0.0.1:{http_port}");
    let ep = endpoint(port);
    let dashboard =
        Proc::spawn("coordinator", &["dashboard", "--connect", &ep, "--listen", &listen], &dir, "dashboard");
    dashboard.wait_for_log("dashboard: http://", LONG);
    let mut browser = Browser::open(&format!("http://{listen}/"), 1280, 900, &dir);
    browser.wait_for(
        "document.getElementById('bus-dot').classList.contains('on')",
        "document.getElementById('bus-text').textContent",
        LONG,
        "the page connected",
    );
    let worker = |name: &str| Proc::spawn("worker", &["--connect", &ep, "--threads", "1", "--name", name], &dir, name);
    let _w0 = worker("w0");
    let w1 = worker("w1");

    // A slow run, so that a worker can be killed in the middle of it.
    let diag = owned(&[
        "--problem",
        "diagnostic",
        "--diagnostic-vars",
        "4",
        "--diagnostic-busy-us",
        "15000",
        "--pop",
        "16",
        "--generations",
        "40",
        "--seed",
        "31",
    ]);
    let diag_out = dir.join("diag");
    let mut all = vec!["run", "--connect", &ep, "--quiet", "--out", diag_out.to_str().unwrap()];
    all.extend(strs(&diag));
    let mut coordinator = Proc::spawn("coordinator", &all, &dir, "coordinator-diag");
    browser.wait_for(
        "document.querySelectorAll('tr.run-row').length === 1",
        "document.body.innerText",
        LONG,
        "the run shown",
    );
    let run = browser.eval("document.querySelector('tr.run-row').dataset.run");
    let run = run.as_str().unwrap().to_string();
    let names = workers_js(&run);
    browser.wait_for(
        &format!("(n => n.some(w => w.startsWith('w0-')) && n.some(w => w.startsWith('w1-')))({names})"),
        &names,
        LONG,
        "both workers in the table",
    );
    w1.signal("KILL");
    browser.wait_for(
        &format!("!{names}.some(w => w.startsWith('w1-'))"),
        &names,
        LONG,
        "the killed worker left the table",
    );
    let phase = browser.eval(&format!("document.querySelector('tr.run-row[data-run=\"{run}\"]').dataset.phase"));
    assert_eq!(phase, "running", "the worker left the table while the run went on");
    assert_eq!(coordinator.wait(LONG), Some(0), "{}", coordinator.log_text());
    assert_eq!(run_id(&diag_out), run);

    // The paper's three suspensions, one study: three runs after one another, overlaid.
    let study = owned(&["--problem", "suspension", "--pop", "24", "--generations", "12", "--seed", "32"]);
    let study_out = dir.join("study");
    let mut all = vec!["run", "--connect", &ep, "--quiet", "--no-plots", "--out", study_out.to_str().unwrap()];
    all.extend(strs(&study));
    let _w2 = worker("w2");
    let mut coordinator = Proc::spawn("coordinator", &all, &dir, "coordinator-study");
    assert_eq!(coordinator.wait(LONG), Some(0), "{}", coordinator.log_text());

    // Every run finished: its generation counter at its last generation, and as many front points
    // on the page as its front.json has designs.
    let outs = [diag_out.clone(), study_out.join("passive"), study_out.join("active"), study_out.join("semi-active")];
    for (out, generations) in outs.iter().zip([40, 12, 12, 12]) {
        let run = run_id(out);
        let designs = front_json(out)["front"].as_array().unwrap().len();
        assert!(designs > 1, "{}: a front", out.display());
        let row = format!("document.querySelector('tr.run-row[data-run=\"{run}\"]')");
        let points = format!("document.querySelectorAll('svg.front circle.point[data-run=\"{run}\"]').length");
        browser.wait_for(
            &format!("!!{row} && {row}.dataset.phase === 'finished' && {row}.querySelector('.generation').dataset.generation === '{generations}' && {points} === {designs}"),
            &format!("[{row} && {row}.innerText, {points}]"),
            LONG,
            &format!("{}: finished at generation {generations} with {designs} front points", out.display()),
        );
    }
    let studies = browser.eval("document.querySelectorAll('section.study').length");
    assert_eq!(studies, 2, "two studies side by side");

    // What an engineer does with a front: its CSV is front.csv itself; hover, sort, parallel axes.
    let semi = study_out.join("semi-active");
    let semi_run = run_id(&semi);
    let (code, csv) = http_get(http_port, &format!("/api/front.csv?run={semi_run}"), &listen);
    assert_eq!((code, csv), (200, front_csv(&semi)), "the page's CSV is the run's front.csv");
    let designs = front_json(&semi)["front"].as_array().unwrap().len();
    browser.eval(&format!("document.querySelector('.tabs button[data-run=\"{semi_run}\"]').click()"));
    let lines = format!("document.querySelectorAll('svg.parallel[data-run=\"{semi_run}\"] path.pc-line').length");
    browser.wait_for(&format!("{lines} === {designs}"), &lines, LONG, "one line per design in parallel coordinates");
    browser.eval(&format!(
        "document.querySelector('svg.front circle.point[data-run=\"{semi_run}\"]').dispatchEvent(new MouseEvent('mousemove', {{bubbles: true, clientX: 50, clientY: 50}}))"
    ));
    let tip =
        browser.eval("document.getElementById('tooltip').hidden ? '' : document.getElementById('tooltip').textContent");
    let tip = tip.as_str().unwrap();
    assert!(
        tip.contains("max_seat_acc = ") && tip.contains("k_front = "),
        "hover shows objectives and variables: {tip}"
    );
    // Sorted by max_roll (a header click), the first row has the smallest roll.
    let roll = format!(
        "[...document.querySelectorAll('table.front-rows[data-run=\"{semi_run}\"] thead th')].findIndex(t => t.textContent.startsWith('max_roll'))"
    );
    browser.eval(&format!(
        "document.querySelectorAll('table.front-rows[data-run=\"{semi_run}\"] thead th')[{roll}].click()"
    ));
    let first = browser.eval(&format!(
        "+document.querySelector('table.front-rows[data-run=\"{semi_run}\"] tbody tr').children[{roll}].textContent"
    ));
    let least = front_json(&semi)["front"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["objectives"]["max_roll"].as_f64().unwrap())
        .fold(f64::INFINITY, f64::min);
    assert!((first.as_f64().unwrap() - least).abs() < 1e-4, "sorted by roll: {first} first, least {least}");

    // A click on a passive design: the dashboard simulates it; its responses beside the limits.
    let passive = run_id(&study_out.join("passive"));
    browser.eval(&format!(
        "document.querySelectorAll('svg.front circle.point[data-run=\"{passive}\"]')[3].dispatchEvent(new MouseEvent('click', {{bubbles: true}}))"
    ));
    browser.wait_for(
        "document.querySelectorAll('svg.response path.trace').length === 10 && document.querySelectorAll('svg.response line.limit').length === 4",
        "[...document.querySelectorAll('.responses')].map(e => e.hidden + ': ' + e.innerText.slice(0, 300))",
        LONG,
        "the time responses of the clicked design, with the limits",
    );
    let artifacts = Path::new(env!("CARGO_TARGET_TMPDIR"));
    browser.eval("document.getElementById('tooltip').hidden = true; window.scrollTo(0, 0)");
    browser.screenshot(&artifacts.join("dashboard.png"));

    // A run whose coordinator dies is shown as lost, not as an error.
    let killed_out = dir.join("killed");
    let mut all = vec!["run", "--connect", &ep, "--quiet", "--out", killed_out.to_str().unwrap()];
    all.extend(strs(&diag));
    let killed = Proc::spawn("coordinator", &all, &dir, "coordinator-killed");
    browser.wait_for(
        "document.querySelectorAll('tr.run-row[data-phase=\"running\"]').length === 1",
        "document.querySelectorAll('tr.run-row').length",
        LONG,
        "the third run under way",
    );
    killed.signal("KILL");
    browser.wait_for(
        "document.querySelectorAll('tr.run-row[data-phase=\"lost\"]').length === 1",
        "[...document.querySelectorAll('tr.run-row')].map(r => r.dataset.phase)",
        LONG,
        "the killed run shown as lost",
    );

    // Rubbish on the bus is counted, never shown; a status forged on a real run's key (no seal
    // of that run's key) is dropped as unverified, not shown as the run's.
    let before = browser.eval("+document.getElementById('unverified').textContent").as_u64().unwrap();
    put_on_bus(port, "suspension-opt/open.0123456789abcdef0123456789abcdef/status", b"{not json");
    put_on_bus(
        port,
        "suspension-opt/open.0123456789abcdef0123456789abcdef/status",
        br#"{"problem":"<img src=x onerror=alert(1)>","generation":1,"generations":2,"evaluations":1,"evaluations_per_s":1,"hypervolume":0,"n_feasible":0,"workers":0,"elapsed_s":1,"finished":false}"#,
    );
    put_on_bus(
        port,
        &format!("suspension-opt/{passive}/status"),
        br#"{"problem":"forgedxyz","generation":1,"generations":2,"evaluations":1,"evaluations_per_s":1,"hypervolume":0,"n_feasible":0,"workers":0,"elapsed_s":1,"finished":false,"seq":999999}"#,
    );
    browser.wait_for(
        &format!("+document.getElementById('unverified').textContent >= {}", before + 3),
        "document.getElementById('unverified').textContent",
        LONG,
        "three unsealed statuses counted as unverified",
    );
    assert_eq!(
        browser.eval("document.body.innerText.includes('forgedxyz')"),
        serde_json::Value::Bool(false),
        "the forged status is not shown"
    );
    assert_eq!(browser.eval("document.querySelectorAll('img').length"), 0);
    assert_eq!(browser.eval("document.querySelectorAll('tr.run-row').length"), 5, "no run made of rubbish");

    // 800 px wide: nothing wider than the window.
    browser.resize(800, 900);
    browser.wait_for(
        "document.documentElement.scrollWidth <= 800",
        "document.documentElement.scrollWidth",
        LONG,
        "the page fits 800 px",
    );
    browser.screenshot(&artifacts.join("dashboard-800.png"));
    eprintln!("screenshots: {}", artifacts.join("dashboard.png").display());

    // Watching changed nothing: the fronts are those of direct runs with the same seeds.
    let direct = dir.join("direct");
    assert_eq!(front_csv(&diag_out), direct_front(&strs(&diag), &direct.join("diag")));
    let mut all = vec!["run", "--direct", "--quiet", "--no-plots", "--out", direct.to_str().unwrap()];
    all.extend(strs(&study));
    let status = Command::new(binary("coordinator")).args(&all).status().unwrap();
    assert!(status.success());
    for kind in ["passive", "active", "semi-active"] {
        assert_eq!(front_csv(&study_out.join(kind)), front_csv(&direct.join(kind)), "{kind}");
    }
}

/// Puts `bytes` on `key` through a client of the router, as any stranger on the bus could.
fn put_on_bus(port: u16, key: &str, bytes: &[u8]) {
    let runtime = tokio::runtime::Runtime::new().unwrap();
    runtime.block_on(async {
        let mut config = zenoh::Config::default();
        config.insert_json5("mode", "\"client\"").unwrap();
        config.insert_json5("connect/endpoints", &format!("[\"{}\"]", endpoint(port))).unwrap();
        config.insert_json5("scouting/multicast/enabled", "false").unwrap();
        let session = zenoh::open(config).await.unwrap();
        session.put(key, bytes.to_vec()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(200)).await;
        session.close().await.unwrap();
    });
}

#[test]
fn run_dashboard_serves_the_in_process_run_and_changes_nothing() {
    let dir = scratch("run-dashboard");
    let http_port = free_port();
    let args = owned(&["--problem", "zdt1", "--pop", "20", "--generations", "400", "--seed", "33"]);
    let out = dir.join("bus");
    let listen = format!("127.0.0.1:{http_port}");
    let mut all = vec!["run", "--quiet", "--out", out.to_str().unwrap(), "--dashboard", &listen];
    all.extend(strs(&args));
    let mut coordinator = Proc::spawn("coordinator", &all, &dir, "coordinator");
    let host = format!("127.0.0.1:{http_port}");
    let deadline = Instant::now() + LONG;
    let seen = loop {
        if std::net::TcpStream::connect(("127.0.0.1", http_port)).is_ok() {
            let (code, body) = http_get(http_port, "/api/state", &host);
            assert_eq!(code, 200, "{body}");
            let state: serde_json::Value = serde_json::from_str(&body).unwrap();
            if let Some(run) = state["runs"].as_array().and_then(|r| r.first()).filter(|r| !r["status"].is_null()) {
                break run.clone();
            }
        }
        assert!(
            coordinator.is_running() && Instant::now() < deadline,
            "no run on the dashboard: {}",
            coordinator.log_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(seen["status"]["problem"], "zdt1", "{seen}");
    let (code, page) = http_get(http_port, "/", &host);
    assert!(code == 200 && page.contains("<script src=\"/app.js\">"), "{code}");
    let (code, _) = http_get(http_port, "/", "attacker.example");
    assert_eq!(code, 421, "another host name (DNS rebinding) is refused");
    for (method, path) in [("POST", "/"), ("PUT", "/api/state"), ("DELETE", "/api/events")] {
        assert_eq!(http(http_port, method, path, &host).0, 405, "{method} {path}: read-only");
    }
    assert_eq!(coordinator.wait(LONG), Some(0), "{}", coordinator.log_text());
    assert_eq!(front_csv(&out), direct_front(&strs(&args), &dir.join("direct")));
}

#[test]
fn a_port_in_use_is_named_and_an_open_address_warns() {
    let dir = scratch("dashboard-cli");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let out = Command::new(binary("coordinator"))
        .args(["dashboard", "--connect", "tcp/127.0.0.1:1", "--listen", &addr])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains(&addr) && stderr.contains("already in use"), "{stderr}");
    let open = Proc::spawn(
        "coordinator",
        &["dashboard", "--connect", "tcp/127.0.0.1:1", "--listen", "0.0.0.0:0"],
        &dir,
        "open",
    );
    open.wait_for_log("warning: the dashboard listens on 0.0.0.0", LONG);
}
