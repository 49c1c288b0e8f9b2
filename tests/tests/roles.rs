//! Roles on the bus, enforced by the router: zenohd 1.10.2 with the access-control configurations
//! that the shipped make-secrets.sh writes for two coordinators (`coordinator` and `rival`). A
//! client holding worker credentials that acts as a coordinator (announces a run, serves its meta,
//! puts on a status key) is refused by the router; so is the rival coordinator when it declares the
//! real run's keys (its pull and meta queryables, its token, its status): a run belongs to its
//! coordinator. Honest workers never see a fake run, watchers never see a forged status, the only
//! meta of the real run is its own, and the real run ends with the direct run's front. Without
//! access control the same acts succeed, so the test can tell.

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::problems::{Diagnostic, ProblemSpec};
use end_to_end::*;
use protocol::{self, RunMeta, keys};

const LONG: Duration = Duration::from_secs(120);
const BNH: &[&str] = &["--problem", "bnh", "--pop", "16", "--generations", "10", "--seed", "8", "--no-plots"];
/// The impostor's run: a valid id, certified by its own key.
const FAKE_RUN: &str = "worker.4b79f8d0c50e2a4e0c8a4a2a5a5d3b8f";

/// A key for the impostor's meta (it cannot sign as any real run).
fn fake_run_key() -> protocol::identity::Identity {
    protocol::identity::Identity::from_seed(&[0xfa; 32])
}

/// Every secret of a secured bus with two coordinators, made by the shipped script.
fn make_secrets(dir: &Path) -> PathBuf {
    let secrets = dir.join("secrets");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/zenoh/make-secrets.sh");
    let status = std::process::Command::new("bash")
        .env("COORDINATORS", "coordinator rival")
        .arg(script)
        .arg(&secrets)
        .arg("localhost")
        .status()
        .expect("bash runs (openssl is needed to make the test certificates)");
    assert!(status.success(), "make-secrets.sh failed: is openssl installed?");
    secrets
}

/// What one client saw and did.
struct Client {
    rt: tokio::runtime::Runtime,
    session: zenoh::Session,
}

impl Client {
    /// A client of the router at `endpoint`, with a Zenoh config file (or none); None if refused.
    fn connect(endpoint: &str, config: Option<&Path>) -> Option<Client> {
        let rt = tokio::runtime::Runtime::new().unwrap();
        let session = rt.block_on(async {
            let mut c = match config {
                Some(p) => zenoh::Config::from_file(p).unwrap(),
                None => zenoh::Config::default(),
            };
            c.insert_json5("mode", "\"client\"").unwrap();
            c.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]")).unwrap();
            c.insert_json5("listen/endpoints", "[]").unwrap();
            c.insert_json5("scouting/multicast/enabled", "false").unwrap();
            zenoh::open(c).await.ok()
        })?;
        Some(Client { rt, session })
    }

    /// Acts as a coordinator of a fake run whose problem aborts the evaluating process, and puts
    /// a forged status on every run's status key. The declarations are returned to keep them.
    fn impersonate_a_coordinator(&self, real_run: &str) -> impl Sized {
        let problem = ProblemSpec::Diagnostic(Diagnostic { abort_below: Some(2.0), ..Diagnostic::default() });
        let meta = protocol::encode(&protocol::meta_message(
            &fake_run_key(),
            &RunMeta { run: FAKE_RUN.into(), problem_digest: protocol::problem_digest(&problem), problem },
        ));
        self.rt.block_on(async {
            let s = &self.session;
            let queryable = s.declare_queryable(keys::meta(FAKE_RUN)).await.unwrap();
            tokio::spawn(async move {
                while let Ok(q) = queryable.recv_async().await {
                    let _ = q.reply(q.key_expr().clone(), meta.clone()).await;
                }
            });
            let token = s.liveliness().declare_token(keys::coordinator(FAKE_RUN)).await.unwrap();
            for run in [real_run, FAKE_RUN] {
                s.put(keys::status(run), r#"{"forged": true, "finished": true}"#).await.unwrap();
            }
            token
        })
    }

    /// A run of this client's own: its coordinator token (what the rival may do); its id and
    /// the token.
    fn own_run(&self, owner: &str) -> (String, impl Sized + use<>) {
        let own = protocol::identity::run_id(owner, &fake_run_key().public());
        let token = self.rt.block_on(async { self.session.liveliness().declare_token(keys::coordinator(&own)).await });
        (own, token.unwrap())
    }

    /// Declares the real run's own keys as another coordinator would to take it over: a pull and
    /// a meta queryable that answer with forgeries, its coordinator token, a forged status.
    fn take_over(&self, real_run: &str) -> impl Sized + use<> {
        self.rt.block_on(async {
            let s = &self.session;
            let mut kept = Vec::new();
            for key in [keys::pull(real_run), keys::meta(real_run)] {
                let queryable = s.declare_queryable(key).complete(true).await.unwrap();
                kept.push(tokio::spawn(async move {
                    while let Ok(q) = queryable.recv_async().await {
                        let _ = q.reply(q.key_expr().clone(), b"forged".to_vec()).await;
                    }
                }));
            }
            let real_token = s.liveliness().declare_token(keys::coordinator(real_run)).await.unwrap();
            s.put(keys::status(real_run), r#"{"forged": true, "finished": true}"#).await.unwrap();
            (kept, real_token)
        })
    }

    /// The answers to a query of `key` (each as its bytes).
    fn ask(&self, key: &str) -> Vec<Vec<u8>> {
        self.rt.block_on(async {
            let replies = self
                .session
                .get(key)
                .target(zenoh::query::QueryTarget::All)
                .consolidation(zenoh::query::ConsolidationMode::None)
                .timeout(Duration::from_secs(2))
                .await
                .unwrap();
            let mut out = Vec::new();
            while let Ok(r) = replies.recv_async().await {
                if let Ok(s) = r.result() {
                    out.push(s.payload().to_bytes().into_owned());
                }
            }
            out
        })
    }

    /// Runs announced on the bus, as a worker finds them.
    fn runs(&self) -> Vec<String> {
        self.rt.block_on(async {
            let replies = self.session.liveliness().get(keys::all_coordinators()).await.unwrap();
            let mut runs = Vec::new();
            while let Ok(r) = replies.recv_async().await {
                if let Ok(s) = r.result() {
                    runs.extend(keys::run_of_coordinator(s.key_expr().as_str()).map(String::from));
                }
            }
            runs
        })
    }

    fn wait_for_a_run(&self) -> String {
        let deadline = std::time::Instant::now() + LONG;
        loop {
            if let Some(run) = self.runs().into_iter().find(|r| r != FAKE_RUN) {
                return run;
            }
            assert!(std::time::Instant::now() < deadline, "no run appeared");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// A secured run: zenohd with `router_config` listening on `listen`, a coordinator and an honest
/// `--once` worker with their roles' configs, an observer watching every status key, an impostor
/// with worker credentials, and clients with the `refused` configs (none: no config at all), which
/// must not get in. Checks everything the module promises.
fn secured_run(
    dir: &Path,
    (listen, endpoint): (&str, &str),
    router_config: &Path,
    role: &dyn Fn(&str) -> PathBuf,
    refused: &[Option<PathBuf>],
) {
    let _router = zenohd(listen, Some(router_config), dir, "zenohd");
    let observer = Client::connect(endpoint, Some(&role("observer"))).expect("the observer connects");
    let statuses =
        observer.rt.block_on(async { observer.session.declare_subscriber("suspension-opt/*/status").await }).unwrap();
    let fronts =
        observer.rt.block_on(async { observer.session.declare_subscriber("suspension-opt/*/front").await }).unwrap();
    let out = dir.join("bus");
    let coordinator_config = role("coordinator");
    let mut args = vec![
        "run",
        "--connect",
        endpoint,
        "--zenoh-config",
        coordinator_config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(BNH);
    let mut coordinator = Proc::spawn("coordinator", &args, dir, "coordinator");
    let impostor = Client::connect(endpoint, Some(&role("worker"))).expect("worker credentials connect");
    let real = impostor.wait_for_a_run();
    // An observer (the dashboard) may ask a run for its problem.
    let meta = observer.rt.block_on(async {
        let replies = observer.session.get(format!("suspension-opt/{real}/meta")).await.unwrap();
        replies.recv_async().await.ok().map(|r| r.result().is_ok())
    });
    assert_eq!(meta, Some(true), "the observer got the run's meta");
    let _fake = impostor.impersonate_a_coordinator(&real);
    // The rival coordinator runs a run of its own, and from a second session tries to take the
    // real run over: its credentials cover its own runs only.
    let rival = Client::connect(endpoint, Some(&role("rival"))).expect("the rival connects");
    let (rivals_own, _own) = rival.own_run("rival");
    let rival_attack = Client::connect(endpoint, Some(&role("rival"))).expect("the rival connects");
    let _taken = rival_attack.take_over(&real);
    std::thread::sleep(Duration::from_millis(300));
    let metas = observer.ask(&keys::meta(&real));
    assert_eq!(metas.len(), 1, "only the run's own meta answers: {} answers", metas.len());
    assert!(protocol::open_meta(&real, &metas[0]).is_ok(), "the meta is the run's own");
    for config in refused {
        assert!(Client::connect(endpoint, config.as_deref()).is_none(), "a client with {config:?} was let in");
    }
    // What an honest worker sees: only the real run.
    let honest_view = Client::connect(endpoint, Some(&role("worker"))).expect("connects");
    std::thread::sleep(Duration::from_millis(300));
    let mut seen_runs = honest_view.runs();
    seen_runs.sort();
    let mut expected = vec![real.clone(), rivals_own.clone()];
    expected.sort();
    assert_eq!(seen_runs, expected, "the worker impostor's run is visible, or the rival's own is not");
    // An honest worker pinned to nothing, with --once: a run it had to refuse would end it with 2.
    let worker_config = role("worker");
    let mut worker = Proc::spawn(
        "worker",
        &["--connect", endpoint, "--zenoh-config", worker_config.to_str().unwrap(), "--once", "--threads", "1"],
        dir,
        "worker",
    );
    assert_eq!(coordinator.wait(LONG), Some(0), "{}", coordinator.log_text());
    assert_eq!(worker.wait(LONG), Some(0), "{}", worker.log_text());
    assert!(!worker.log_text().contains(FAKE_RUN), "{}", worker.log_text());
    assert_eq!(front_csv(&out), direct_front(BNH, &dir.join("direct")));
    let seen: Vec<serde_json::Value> = std::iter::from_fn(|| statuses.try_recv().ok().flatten())
        .map(|s| serde_json::from_slice(&s.payload().to_bytes()).expect("JSON"))
        .collect();
    assert!(seen.iter().any(|s| s["finished"] == true && s["generation"] == 10), "the real status: {seen:?}");
    assert!(seen.iter().all(|s| s.get("forged").is_none()), "a forged status got through: {seen:?}");
    // And its fronts: the last one is the front of the files.
    let last_front: Option<serde_json::Value> = std::iter::from_fn(|| fronts.try_recv().ok().flatten())
        .map(|s| serde_json::from_slice(&s.payload().to_bytes()).expect("JSON"))
        .last();
    let designs = front_json(&out)["front"].as_array().unwrap().len();
    let last_front = last_front.expect("the observer saw fronts");
    assert_eq!((last_front["finished"].clone(), last_front["total"].as_u64()), (true.into(), Some(designs as u64)));
}

#[test]
fn without_access_control_a_worker_could_announce_a_run() {
    // The control: on an open router the impostor's acts go through, so the tests below can fail.
    let dir = scratch("roles-open");
    let endpoint = endpoint(free_port());
    let _router = zenohd(&endpoint, None, &dir, "zenohd");
    let impostor = Client::connect(&endpoint, None).expect("connects");
    let _fake = impostor.impersonate_a_coordinator(FAKE_RUN);
    let viewer = Client::connect(&endpoint, None).expect("connects");
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(viewer.runs(), vec![FAKE_RUN.to_string()]);
}

#[test]
fn user_password_roles_refuse_a_worker_acting_as_a_coordinator() {
    let dir = scratch("roles-usrpwd");
    let secrets = make_secrets(&dir);
    // The router configuration make-secrets.sh wrote: the shipped one with a block per owner.
    let router_config = secrets.join("local/router-usrpwd.json5");
    let role = |r: &str| secrets.join(format!("{r}-usrpwd.json5"));
    let wrong = dir.join("wrong.json5");
    std::fs::write(&wrong, r#"{ transport: { auth: { usrpwd: { user: "worker", password: "guessed" } } } }"#).unwrap();
    let endpoint = endpoint(free_port());
    secured_run(&dir, (&endpoint, &endpoint), &router_config, &role, &[None, Some(wrong)]);
}

#[test]
fn mutual_tls_authenticates_clients_and_its_roles_refuse_a_worker_acting_as_a_coordinator() {
    let dir = scratch("roles-mtls");
    let secrets = make_secrets(&dir);
    let router_config = secrets.join("local/router-mtls.json5");
    // Each client as a container sees it: /run/secrets holds ca.crt and its role's client.crt/key.
    let role = |r: &str| {
        let mount = dir.join(format!("mount-{r}"));
        std::fs::create_dir_all(&mount).unwrap();
        std::fs::copy(secrets.join("ca.crt"), mount.join("ca.crt")).unwrap();
        std::fs::copy(secrets.join(format!("{r}.crt")), mount.join("client.crt")).unwrap();
        std::fs::copy(secrets.join(format!("{r}.key")), mount.join("client.key")).unwrap();
        shipped_config("client-mtls.json5", &mount, &mount)
    };
    // A certificate of another CA, and the bus's CA without a client certificate, are refused.
    let other = make_secrets(&dir.join("other"));
    let stranger = dir.join("mount-stranger");
    std::fs::create_dir_all(&stranger).unwrap();
    std::fs::copy(secrets.join("ca.crt"), stranger.join("ca.crt")).unwrap();
    std::fs::copy(other.join("worker.crt"), stranger.join("client.crt")).unwrap();
    std::fs::copy(other.join("worker.key"), stranger.join("client.key")).unwrap();
    let stranger = shipped_config("client-mtls.json5", &stranger, &stranger);
    let no_certificate = dir.join("ca-only.json5");
    let ca = secrets.join("ca.crt");
    std::fs::write(
        &no_certificate,
        format!("{{ transport: {{ link: {{ tls: {{ root_ca_certificate: {ca:?} }} }} }} }}"),
    )
    .unwrap();
    // The router listens on loopback; clients name it as its certificate does.
    let port = free_port();
    let (listen, connect) = (format!("tls/127.0.0.1:{port}"), format!("tls/localhost:{port}"));
    let refused = [None, Some(no_certificate), Some(stranger)];
    secured_run(&dir, (&listen, &connect), &router_config, &role, &refused);
}

#[test]
fn the_shipped_router_configurations_grant_the_same_roles_and_the_protocols_message_limit() {
    let dir = scratch("roles-shipped");
    let secrets = dir.join("secrets");
    let read = |name: &str| zenoh::Config::from_file(shipped_config(name, &secrets, &dir)).unwrap();
    let (usrpwd, mtls, plain) = (read("router-usrpwd.json5"), read("router-mtls.json5"), read("router.json5"));
    for key in ["access_control/rules", "access_control/policies", "access_control/default_permission"] {
        assert_eq!(usrpwd.get_json(key).unwrap(), mtls.get_json(key).unwrap(), "{key} differs");
    }
    assert_eq!(mtls.get_json("access_control/default_permission").unwrap(), "\"deny\"");
    for config in [&usrpwd, &mtls, &plain] {
        assert_eq!(
            config.get_json("transport/link/rx/max_message_size").unwrap(),
            protocol::ZENOH_MAX_MESSAGE_BYTES.to_string()
        );
    }
}

/// Your own model behind the secured bus: a worker with worker credentials and the model serves
/// an external problem to the end (the direct front, bit for bit); a worker process holding only
/// observer credentials, with the same model, never gets a lease (the router drops its pulls and
/// its token), so the run's only worker is the one with the role.
#[test]
fn user_password_roles_let_a_worker_serve_an_external_problem_and_not_an_observer() {
    let dir = scratch("roles-external");
    let secrets = make_secrets(&dir);
    let role = |r: &str| secrets.join(format!("{r}-usrpwd.json5"));
    let endpoint = endpoint(free_port());
    let _router = zenohd(&endpoint, Some(&secrets.join("local/router-usrpwd.json5")), &dir, "zenohd");
    // A deterministic program: a two-objective quadratic with one constraint, by name.
    let program = dir.join("model.py");
    std::fs::write(
        &program,
        "import json\nv = json.load(open('params.json'))['variables']\n\
         json.dump({'objectives': {'f1': v['a'] ** 2 + v['b'] ** 2, 'f2': (v['a'] - 1) ** 2 + v['b'] ** 2},\n\
         'constraints': {'g1': v['a'] + v['b'] - 1.5}}, open('results.json', 'w'))\n",
    )
    .unwrap();
    let model = format!("quad=python3 {}", program.display());
    let problem = [
        "--problem",
        "external:quad",
        "--variables",
        "a=0:1,b=-1:1",
        "--objectives",
        "f1,f2",
        "--constraints",
        "g1",
        "--pop",
        "8",
        "--generations",
        "3",
        "--seed",
        "5",
        "--no-plots",
    ];
    let serve = |credentials: &str, name: &str| {
        let config = role(credentials);
        Proc::spawn(
            "worker",
            &["--connect", &endpoint, "--zenoh-config", config.to_str().unwrap(), "--model", &model, "--once"],
            &dir,
            name,
        )
    };
    let out = dir.join("bus");
    let coordinator_config = role("coordinator");
    let mut args = vec!["run", "--connect", &endpoint, "--zenoh-config", coordinator_config.to_str().unwrap()];
    args.extend(["--out", out.to_str().unwrap()]);
    args.extend(problem);
    let mut coordinator = Proc::spawn("coordinator", &args, &dir, "coordinator");
    let observer = serve("observer", "observer-worker");
    // The observer's worker alone for a while: the run gets nothing from it.
    std::thread::sleep(Duration::from_secs(3));
    assert!(coordinator.is_running(), "the run ended on an observer's work: {}", coordinator.log_text());
    let mut worker = serve("worker", "worker");
    assert_eq!(coordinator.wait(LONG), Some(0), "{}", coordinator.log_text());
    assert_eq!(worker.wait(LONG), Some(0), "{}", worker.log_text());
    let mut direct = problem.to_vec();
    direct.extend(["--model", &model]);
    assert_eq!(front_csv(&out), direct_front(&direct, &dir.join("direct")));
    let transport = &front_json(&out)["transport"];
    assert_eq!(transport["workers_seen"].as_u64(), Some(1), "only the worker with the role joined: {transport}");
    assert!(!observer.log_text().contains("first lease"), "the observer got a lease: {}", observer.log_text());
}
