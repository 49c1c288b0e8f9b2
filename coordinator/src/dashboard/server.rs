//! The dashboard's HTTP server: the page and its files (inside the binary), the page's events
//! (server-sent), a front as CSV, and a front member's time responses. Only GET; nothing here
//! acts on a run. Every response forbids other origins' scripts, frames and sniffing; on a
//! loopback address, requests naming another host (DNS rebinding) are refused.

use std::convert::Infallible;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use axum::extract::{Query, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use serde::Deserialize;
use tokio::sync::Semaphore;

use protocol;

use super::{Hub, Seen, simulate};

const INDEX: &str = include_str!("assets/index.html");
const SCRIPT: &str = include_str!("assets/app.js");
const STYLE: &str = include_str!("assets/style.css");

/// Updates are sent to a page at most this often (changes in between are coalesced).
const UPDATE_PERIOD: Duration = Duration::from_millis(250);
/// Simulations run at once; more wait (up to [`SIMULATION_WAIT`]).
const SIMULATIONS: usize = 2;
const SIMULATION_WAIT: Duration = Duration::from_secs(5);
/// Pages followed at once (each holds one event stream).
const MAX_PAGES: usize = 64;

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
    simulations: Arc<Semaphore>,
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
    let local = listener.local_addr()?;
    let hosts = if is_loopback(&local) {
        vec!["127.0.0.1".into(), "localhost".into(), "[::1]".into(), local.ip().to_string()]
    } else {
        Vec::new()
    };
    let app = App {
        hub,
        simulations: Arc::new(Semaphore::new(SIMULATIONS)),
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
        served = axum::serve(listener, router) => served.context("the dashboard's server"),
        () = shutdown => Ok(()),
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
    Sse::new(stream).keep_alive(KeepAlive::default()).into_response()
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
/// process's threads, a few at a time.
async fn simulate_point(State(app): State<App>, Query(q): Query<PointQuery>) -> Response {
    if !protocol::valid_run_id(&q.run) {
        return bad_request("not a run id");
    }
    let found = app.hub.with_board(|b, _| b.point(&q.run, q.point).map(|(spec, p)| (spec.clone(), p.x.clone())));
    let Some((spec, x)) = found else {
        return (StatusCode::NOT_FOUND, "no such front member, or the run's problem is not known\n").into_response();
    };
    let Ok(Ok(_permit)) = tokio::time::timeout(SIMULATION_WAIT, app.simulations.clone().acquire_owned()).await else {
        return (StatusCode::SERVICE_UNAVAILABLE, "busy simulating; try again\n").into_response();
    };
    match tokio::task::spawn_blocking(move || simulate::simulate(&spec, &x)).await {
        Ok(Ok(value)) => json_response(&value),
        Ok(Err(why)) => (StatusCode::UNPROCESSABLE_ENTITY, format!("{why}\n")).into_response(),
        Err(_) => (StatusCode::INTERNAL_SERVER_ERROR, "the simulation failed\n").into_response(),
    }
}
