//! User/password authentication on the bus: a worker with wrong credentials (or none) is refused
//! by the router, keeps retrying with a clear log line, and the run is unaffected.

use std::time::Duration;

use end_to_end::*;

const LONG: Duration = Duration::from_secs(120);

/// Runs `coordinator <args> --zenoh-config <cfg> --out DIR/bus` to the end; the output directory.
fn secured_run(dir: &std::path::Path, args: &[&str], zenoh_config: &str) -> std::path::PathBuf {
    let out = dir.join("bus");
    let all = [args, &["--zenoh-config", zenoh_config, "--out", out.to_str().unwrap()]].concat();
    let mut coord = Proc::spawn("coordinator", &all, dir, "coordinator");
    assert_eq!(coord.wait(LONG), Some(0), "{}", coord.log_text());
    out
}

#[test]
fn a_worker_with_wrong_credentials_is_refused_and_the_run_is_unaffected() {
    let dir = scratch("usrpwd");
    let credentials = dir.join("credentials.txt");
    std::fs::write(&credentials, "coordinator:c-secret\nworker:w-secret\n").unwrap();
    let write = |name: &str, user: &str, password: &str, dictionary: bool| {
        let dict =
            if dictionary { format!(", dictionary_file: {:?}", credentials.to_str().unwrap()) } else { String::new() };
        let path = dir.join(name);
        std::fs::write(
            &path,
            format!("{{ transport: {{ auth: {{ usrpwd: {{ user: {user:?}, password: {password:?}{dict} }} }} }} }}"),
        )
        .unwrap();
        path.to_str().unwrap().to_string()
    };
    let (router_cfg, coord_cfg) =
        (write("router.json5", "router", "r-secret", true), write("coord.json5", "coordinator", "c-secret", false));
    let (good_cfg, bad_cfg) =
        (write("good.json5", "worker", "w-secret", false), write("bad.json5", "worker", "guess", false));
    let port = free_port();
    let ep = endpoint(port);
    let router =
        Proc::spawn("coordinator", &["router", "--listen", &ep, "--zenoh-config", &router_cfg], &dir, "router");
    router.wait_for_log("router listening", LONG);
    let bad = Proc::spawn("worker", &["--connect", &ep, "--zenoh-config", &bad_cfg, "--name", "bad"], &dir, "bad");
    let anonymous = Proc::spawn("worker", &["--connect", &ep, "--name", "anonymous"], &dir, "anonymous");
    let mut good = Proc::spawn(
        "worker",
        &["--connect", &ep, "--zenoh-config", &good_cfg, "--once", "--name", "good"],
        &dir,
        "good",
    );
    let args = ["run", "--problem", "bnh", "--pop", "16", "--generations", "10", "--seed", "8", "--connect", &ep];
    let out = secured_run(&dir, &args, &coord_cfg);
    assert_eq!(good.wait(LONG), Some(0));
    for refused in [&bad, &anonymous] {
        refused.wait_for_log_n("do the credentials of --zenoh-config match", 2, LONG);
        assert!(!refused.log_text().contains("serving run"), "{} was let in", refused.name);
    }
    assert!(good.log_text().contains("serving run"));
    assert_eq!(front_csv(&out), direct_front(&args[1..9], &dir.join("direct")));
}

#[test]
fn tls_on_the_bus_with_a_local_ca_and_a_client_without_it_is_refused() {
    let dir = scratch("tls");
    let certs = dir.join("certs");
    let status = std::process::Command::new("bash")
        .arg(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/zenoh/make-certs.sh"))
        .arg(&certs)
        .arg("localhost")
        .status()
        .expect("bash runs (openssl is needed to make the test certificates)");
    assert!(status.success(), "make-certs.sh failed: is openssl installed?");
    let write = |name: &str, body: String| {
        let path = dir.join(name);
        std::fs::write(&path, body).unwrap();
        path.to_str().unwrap().to_string()
    };
    let c = |f: &str| certs.join(f).to_str().unwrap().to_string();
    let router_cfg = write(
        "router.json5",
        format!(
            "{{ transport: {{ link: {{ tls: {{ listen_private_key: {:?}, listen_certificate: {:?} }} }} }} }}",
            c("router.key"),
            c("router.crt")
        ),
    );
    let client_cfg = write(
        "client.json5",
        format!("{{ transport: {{ link: {{ tls: {{ root_ca_certificate: {:?} }} }} }} }}", c("ca.crt")),
    );
    let port = free_port();
    let (listen, connect) = (format!("tls/127.0.0.1:{port}"), format!("tls/localhost:{port}"));
    let router =
        Proc::spawn("coordinator", &["router", "--listen", &listen, "--zenoh-config", &router_cfg], &dir, "router");
    router.wait_for_log("router listening", LONG);
    let untrusting = Proc::spawn("worker", &["--connect", &connect, "--name", "untrusting"], &dir, "untrusting");
    let mut good =
        Proc::spawn("worker", &["--connect", &connect, "--zenoh-config", &client_cfg, "--once"], &dir, "good");
    let args = ["run", "--problem", "zdt2", "--pop", "16", "--generations", "10", "--seed", "3", "--connect", &connect];
    let out = secured_run(&dir, &args, &client_cfg);
    assert_eq!(good.wait(LONG), Some(0));
    untrusting.wait_for_log_n("cannot reach a Zenoh router", 2, LONG);
    assert!(!untrusting.log_text().contains("serving run"));
    assert_eq!(front_csv(&out), direct_front(&args[1..9], &dir.join("direct")));
}
