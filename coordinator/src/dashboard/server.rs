//! The dashboard's HTTP server: the page and its files (inside the binary), the page's events
//! (server-sent), a front as CSV, and a front member's time responses. Only GET; nothing here
//! acts on a run. Every response forbids other origins' scripts, frames and sniffing; on a
//! loopback address, requests naming another host (DNS rebinding) are refused. Connections are
//! bounded ([`Limits`]): beyond [`MAX_CONNECTIONS`] a new one is closed at once, and one that
//! sends no whole request head for [`IDLE_TIMEOUT`] (after it opens, or after its last response)
//! is closed, so idle sockets cannot grow the dashboard's memory.

use std::convert::Infallible;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Result;
use axum::extract::{Query, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use serde::Deserialize;
use tokio::sync::Semaphore;

use common::log_limit::{Level, LogLimiter, LogLine};
use protocol;

use super::slots::{NoSlot, Slots};
use super::{Hub, Seen, simulate};

const INDEX: &str = include_str!("assets/index.html");
const SCRIPT: &str = include_str!("assets/app.js");
const STYLE: &str = include_str!("assets/style.css");

/// Updates are sent to a page at most this often (changes in between are coalesced).
const UPDATE_PERIOD: Duration = Duration::from_millis(250);
/// Simulations run at once (one per run at most); more wait (up to [`SIMULATION_WAIT`]).
const SIMULATIONS: usize = 2;
const SIMULATION_WAIT: Duration = Duration::from_secs(5);
/// A simulation not done by then is answered as too slow (it keeps its slot until it ends; its
/// cost was checked before it started, so it does end).
const SIMULATION_TIMEOUT: Duration = Duration::from_secs(10);
/// Pages followed at once (each holds one event stream).
const MAX_PAGES: usize = 64;
/// Event streams send a comment this often when nothing changed, so that a stream is never idle.
const KEEP_ALIVE: Duration = Duration::from_secs(5);
/// Connections served at once.
pub const MAX_CONNECTIONS: usize = 256;
/// A connection without a whole request head for this long is closed.
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(10);
/// Bytes a connection buffers at most (a larger request head is refused).
const MAX_BUFFER_BYTES: usize = 16 << 10;

/// What the server allows its connections.
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    pub connections: usize,
    pub idle: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Self { connections: MAX_CONNECTIONS, idle: IDLE_TIMEOUT }
    }
}

const POLICY: &str = "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; \
                      connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

/// Binds the server's address; a port in use is named as such.
pub async fn bind(addr: SocketAddr) -> Result<tokio::net::TcpListener> {
    tokio::net::TcpListener::bind(addr).await.map_err(|e| {
        let why = if e.kind() == std::io::ErrorKind::AddrInUse {
            format!(
                "port {} is already in use on {} (another dashboard?); choose another with --listen",
                addr.port(),
                addr.ip()
            )
        } else {
            e.to_string()
        };
        anyhow::anyhow!("the dashboard cannot listen on {addr}: {why}")
    })
}

/// True when the address is reachable from this host only.
pub fn is_loopback(addr: &SocketAddr) -> bool {
    addr.ip().is_loopback()
}

#[derive(Clone)]
struct App {
    hub: Arc<Hub>,
    simulations: Slots,
    pages: Arc<Semaphore>,
    /// Only these host names are served (empty: any), against DNS rebinding.
    hosts: Arc<Vec<String>>,
}

/// Serves the dashboard on `listener` until `shutdown` completes.
pub async fn serve(
    listener: tokio::net::TcpListener,
    hub: Arc<Hub>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<()> {
    serve_with(listener, hub, Limits::default(), shutdown).await
}

/// [`serve`] with the connection limits `limits`.
pub async fn serve_with(
    listener: tokio::net::TcpListener,
    hub: Arc<Hub>,
    limits: Limits,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<()> {
    let local = listener.local_addr()?;
    let hosts = if is_loopback(&local) {
        vec!["127.0.0.1".into(), "localhost".into(), "[::1]".into(), local.ip().to_string()]
    } else {
        Vec::new()
    };
    let app = App {
        hub,
        simulations: Slots::new(SIMULATIONS),
        pages: Arc::new(Semaphore::new(MAX_PAGES)),
        hosts: Arc::new(hosts),
    };
    let router = axum::Router::new()
        .route("/", get(|| async { asset(INDEX, "text/html; charset=utf-8") }))
        .route("/app.js", get(|| async { asset(SCRIPT, "text/javascript; charset=utf-8") }))
        .route("/style.css", get(|| async { asset(STYLE, "text/css; charset=utf-8") }))
        .route("/api/state", get(state))
        .route("/api/events", get(events))
        .route("/api/front.csv", get(front_csv))
        .route("/api/simulate", get(simulate_point))
        .layer(middleware::from_fn_with_state(app.clone(), guard))
        .with_state(app);
    // Not a graceful shutdown: the pages' event streams never end by themselves.
    tokio::select! {
        () = accept(listener, router, limits) => Ok(()),
        () = shutdown => Ok(()),
    }
}

/// Writes the log lines due at `now`.
fn flush(log: &mut LogLimiter, now: Duration, lines: &mut Vec<LogLine>) {
    log.flush(now, lines);
    for line in lines.drain(..) {
        tracing::warn!("{}", line.text);
    }
}

/// Accepts connections for ever, each served on a task of its own within `limits`.
async fn accept(listener: tokio::net::TcpListener, router: axum::Router, limits: Limits) {
    let open = Arc::new(Semaphore::new(limits.connections));
    let mut log = LogLimiter::new(Duration::from_secs(10));
    let started = std::time::Instant::now();
    let mut lines = Vec::new();
    loop {
        let accepted = listener.accept().await;
        let now = started.elapsed();
        let stream = match accepted {
            Ok((stream, _)) => stream,
            Err(e) => {
                // Out of file descriptors, say: the connections open go on; try again soon.
                log.log(now, Level::Warn, "accept", || format!("dashboard: cannot accept: {e}"), &mut lines);
                flush(&mut log, now, &mut lines);
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let Ok(permit) = open.clone().try_acquire_owned() else {
            let why = || format!("dashboard: {} connections open; closing new ones", limits.connections);
            log.log(now, Level::Warn, "full", why, &mut lines);
            flush(&mut log, now, &mut lines);
            continue; // dropped: closed at once
        };
        flush(&mut log, now, &mut lines);
        let _ = stream.set_nodelay(true);
        let service = TowerToHyperService::new(router.clone());
        tokio::spawn(async move {
            let mut http = hyper::server::conn::http1::Builder::new();
            // The head's timer runs from when the connection waits for a request: idle or slow
            // clients are closed alike.
            http.timer(TokioTimer::new()).header_read_timeout(limits.idle).max_buf_size(MAX_BUFFER_BYTES);
            let _ = http.serve_connection(TokioIo::new(stream), service).await;
            drop(permit);
        });
    }
}

fn asset(body: &'static str, content_type: &'static str) -> Response {
    ([(header::CONTENT_TYPE, content_type)], body).into_response()
}

fn json_response(value: &serde_json::Value) -> Response {
    ([(header::CONTENT_TYPE, "application/json")], value.to_string()).into_response()
}

/// Refuses other hosts, then adds the headers every response carries.
async fn guard(State(app): State<App>, request: Request, next: Next) -> Response {
    if !app.hosts.is_empty() {
        let host = request.headers().get(header::HOST).and_then(|h| h.to_str().ok()).unwrap_or_default();
        let name = match host.rsplit_once(':') {
            Some((name, port)) if port.bytes().all(|b| b.is_ascii_digit()) => name,
            _ => host,
        };
        if !app.hosts.iter().any(|h| h == name) {
            return (StatusCode::MISDIRECTED_REQUEST, "this dashboard answers only to its loopback address\n")
                .into_response();
        }
    }
    let mut response = next.run(request).await;
    let headers = response.headers_mut();
    headers.insert(header::CONTENT_SECURITY_POLICY, HeaderValue::from_static(POLICY));
    headers.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    headers.insert(header::REFERRER_POLICY, HeaderValue::from_static("no-referrer"));
    headers.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    response
}

/// Everything known now, as one update.
async fn state(State(app): State<App>) -> Response {
    json_response(&app.hub.update_since(&mut Seen::new()))
}

/// The page's live feed: everything at first, then what changed, at most every [`UPDATE_PERIOD`].
async fn events(State(app): State<App>) -> Response {
    let Ok(permit) = app.pages.clone().try_acquire_owned() else {
        return (StatusCode::SERVICE_UNAVAILABLE, "too many pages follow this dashboard\n").into_response();
    };
    // The permit lives as long as the stream.
    let start = (app.hub.clone(), app.hub.subscribe(), Seen::new(), true, permit);
    let stream = futures_util::stream::unfold(start, |(hub, mut changes, mut seen, first, permit)| async move {
        if !first {
            changes.changed().await.ok()?;
            tokio::time::sleep(UPDATE_PERIOD).await;
            changes.borrow_and_update();
        }
        let update = hub.update_since(&mut seen);
        let event: Result<Event, Infallible> = Ok(Event::default().event("update").data(update.to_string()));
        Some((event, (hub, changes, seen, false, permit)))
    });
    Sse::new(stream).keep_alive(KeepAlive::new().interval(KEEP_ALIVE)).into_response()
}

#[derive(Deserialize)]
struct RunQuery {
    run: String,
}

fn bad_request(why: &str) -> Response {
    (StatusCode::BAD_REQUEST, format!("{why}\n")).into_response()
}

async fn front_csv(State(app): State<App>, Query(q): Query<RunQuery>) -> Response {
    if !protocol::valid_run_id(&q.run) {
        return bad_request("not a run id");
    }
    let Some(csv) = app.hub.with_board(|b, _| b.front_csv(&q.run)) else {
        return (StatusCode::NOT_FOUND, "no front known for this run\n").into_response();
    };
    let disposition = format!("attachment; filename=\"front-{}.csv\"", &q.run[..8]);
    ([(header::CONTENT_TYPE, "text/csv; charset=utf-8".to_string()), (header::CONTENT_DISPOSITION, disposition)], csv)
        .into_response()
}

#[derive(Deserialize)]
struct PointQuery {
    run: String,
    point: usize,
}

/// Simulates point `point` of run `run`'s front (as the page last received it) on this
/// process's threads: only if its cost is within the budget, a few at a time and one per run,
/// answered as too slow after [`SIMULATION_TIMEOUT`].
async fn simulate_point(State(app): State<App>, Query(q): Query<PointQuery>) -> Response {
    if !protocol::valid_run_id(&q.run) {
        return bad_request("not a run id");
    }
    let found = app.hub.with_board(|b, _| b.point(&q.run, q.point).map(|(spec, p)| (spec.clone(), p.x.clone())));
    let Some((spec, x)) = found else {
        return (StatusCode::NOT_FOUND, "no such front member, or the run's problem is not known\n").into_response();
    };
    // Before a slot is taken: a costly meta costs nothing.
    if let Err(why) = simulate::simulable(&spec) {
        return (StatusCode::UNPROCESSABLE_ENTITY, format!("{why}\n")).into_response();
    }
    let slot = match app.simulations.take(&q.run, SIMULATION_WAIT).await {
        Ok(slot) => slot,
        Err(NoSlot::RunBusy) => {
            return (StatusCode::TOO_MANY_REQUESTS, "a design of this run is being simulated; try again\n")
                .into_response();
        }
        Err(NoSlot::AllBusy) => {
            return (StatusCode::SERVICE_UNAVAILABLE, "busy simulating; try again\n").into_response();
        }
    };
    let task = tokio::task::spawn_blocking(move || {
        let _slot = slot; // held until the simulation ends, answered or not
        simulate::simulate(&spec, &x)
    });
    match tokio::time::timeout(SIMULATION_TIMEOUT, task).await {
        Ok(Ok(Ok(value))) => json_response(&value),
        Ok(Ok(Err(why))) => (StatusCode::UNPROCESSABLE_ENTITY, format!("{why}\n")).into_response(),
        Ok(Err(_)) => (StatusCode::INTERNAL_SERVER_ERROR, "the simulation failed\n").into_response(),
        Err(_) => (StatusCode::SERVICE_UNAVAILABLE, "the simulation took too long\n").into_response(),
    }
}

#[cfg(test)]
mod tests {
    use std::io::{ErrorKind, Read, Write};
    use std::net::TcpStream;
    use std::time::Instant;

    use common::design::SuspensionKind;
    use common::problems::ProblemSpec;
    use protocol::RunMeta;

    use super::*;
    use crate::dashboard::board::tests::{TestRun, front_json};
    use crate::tap::Sample;

    /// A dashboard served on a loopback port of its own, within `limits`.
    fn start(limits: Limits) -> (tokio::runtime::Runtime, SocketAddr, Arc<Hub>) {
        let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
        let listener = runtime.block_on(bind("127.0.0.1:0".parse().unwrap())).unwrap();
        let addr = listener.local_addr().unwrap();
        let hub = Hub::new();
        runtime.spawn(serve_with(listener, hub.clone(), limits, std::future::pending()));
        (runtime, addr, hub)
    }

    /// Whether the server closed `socket` (EOF or reset) before `within`.
    fn closed_within(socket: &mut TcpStream, within: Duration) -> bool {
        let deadline = Instant::now() + within;
        let mut buf = [0u8; 4096];
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            socket.set_read_timeout(Some(left)).unwrap();
            match socket.read(&mut buf) {
                Ok(0) => return true,
                Ok(_) => continue, // a response; wait for the close after it
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => return false,
                Err(_) => return true,
            }
        }
    }

    /// One GET on a connection of its own: the status code and body.
    fn get(addr: SocketAddr, path: &str) -> Option<(u16, String)> {
        let mut socket = TcpStream::connect(addr).ok()?;
        socket.set_read_timeout(Some(Duration::from_secs(60))).ok()?;
        write!(socket, "GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n").ok()?;
        let mut text = String::new();
        socket.read_to_string(&mut text).ok()?;
        let code = text.split(' ').nth(1)?.parse().ok()?;
        Some((code, text.split_once("\r\n\r\n")?.1.to_string()))
    }

    #[test]
    fn connections_beyond_the_limit_are_closed_at_once_and_a_freed_place_serves_again() {
        // Idle connections are not closed by time here: only the limit closes the ninth.
        let (_runtime, addr, _hub) = start(Limits { connections: 8, idle: Duration::from_secs(600) });
        let mut held: Vec<TcpStream> = (0..8).map(|_| TcpStream::connect(addr).unwrap()).collect();
        let mut ninth = TcpStream::connect(addr).unwrap();
        assert!(closed_within(&mut ninth, Duration::from_secs(30)), "the ninth connection is closed");
        assert!(!closed_within(&mut held[0], Duration::from_millis(200)), "the eight stay open");
        held.truncate(7);
        let deadline = Instant::now() + Duration::from_secs(30);
        let served = loop {
            if let Some((code, _)) = get(addr, "/api/state") {
                break code;
            }
            assert!(Instant::now() < deadline, "a freed place serves again");
        };
        assert_eq!(served, 200);
    }

    #[test]
    fn idle_and_slow_connections_are_closed_and_their_places_freed() {
        let limits = Limits { connections: MAX_CONNECTIONS, idle: Duration::from_secs(1) };
        let (_runtime, addr, _hub) = start(limits);
        // A kept-alive connection after its response is idle too.
        let mut kept = TcpStream::connect(addr).unwrap();
        write!(kept, "GET /api/state HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n").unwrap();
        // Slowloris: a request head that never ends, a byte at a time.
        let mut slow = TcpStream::connect(addr).unwrap();
        slow.write_all(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n").unwrap();
        let dribble = std::thread::spawn(move || {
            let deadline = Instant::now() + Duration::from_secs(60);
            while Instant::now() < deadline {
                if slow.write_all(b"X").is_err() {
                    return true; // closed by the server
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            false
        });
        // Then more idle connections than places.
        let mut idle: Vec<TcpStream> = (0..MAX_CONNECTIONS + 42).map(|_| TcpStream::connect(addr).unwrap()).collect();
        let closed = idle
            .iter_mut()
            .chain([&mut kept])
            .map(|s| closed_within(s, Duration::from_secs(60)))
            .filter(|c| *c)
            .count();
        assert_eq!(closed, MAX_CONNECTIONS + 43, "every idle connection is closed");
        assert!(dribble.join().unwrap(), "the slow request head is cut off");
        assert_eq!(get(addr, "/api/state").map(|(code, _)| code), Some(200), "and the server still serves");
    }

    /// A verified run on `hub` whose problem is the paper's passive one with `t_end_s`, and a front.
    fn run_with_meta(hub: &Hub, seed: u8, t_end_s: f64) -> String {
        let run = TestRun::new(seed, "open");
        let config = crate::config::RunConfig::default();
        let mut problem = crate::jobs::problem_spec(&config, Some(SuspensionKind::Passive), false).unwrap();
        let ProblemSpec::Suspension(spec) = &mut problem else { unreachable!() };
        spec.scenario.sim.t_end_s = t_end_s;
        spec.scenario.sim.dt_s = 1e-3;
        let bounds = problem.build().unwrap().bounds();
        let meta = RunMeta { run: run.id.clone(), problem_digest: protocol::problem_digest(&problem), problem };
        let meta = protocol::encode(&protocol::meta_message(&run.identity, &meta));
        hub.apply(Sample::Announced { run: run.id.clone(), meta: Some(meta) });
        let mut front = front_json(1, 2);
        for p in front["points"].as_array_mut().unwrap() {
            p["x"] = serde_json::json!(bounds.iter().map(|(l, u)| 0.5 * (l + u)).collect::<Vec<_>>());
        }
        front["variables"] = serde_json::json!((0..bounds.len()).map(|i| format!("x{i}")).collect::<Vec<_>>());
        hub.apply(run.put("front", front.to_string().into_bytes()));
        run.id
    }

    #[test]
    fn a_click_on_a_design_of_a_costly_run_is_refused_before_it_runs_and_others_still_simulate() {
        let (_runtime, addr, hub) = start(Limits::default());
        // 2,000 s at 1 ms: within the protocol's budget, so a run may have it.
        let costly = run_with_meta(&hub, 1, 2000.0);
        let cheap = run_with_meta(&hub, 2, 5.0);
        assert!(hub.with_board(|b, _| b.point(&costly, 0).is_some()), "the costly run's meta opened");
        let (code, why) = get(addr, &format!("/api/simulate?run={costly}&point=0")).unwrap();
        assert_eq!(code, 422, "{why}");
        assert!(why.contains("2000000 steps"), "{why}");
        let (code, body) = get(addr, &format!("/api/simulate?run={cheap}&point=1")).unwrap();
        assert_eq!(code, 200, "{body}");
        assert!(body.contains("\"panels\""));
    }
}
