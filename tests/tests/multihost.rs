//! A run across two "hosts" on this one machine, with the real binaries: the head (`launch
//! train` with a bridge listening on 127.0.0.1) and an actor host (`launch actors`), each
//! with its own iceoryx2 prefix so they share no shared-memory file, Zenoh only over
//! 127.0.0.1. Remote actors' transitions reach the learner and every one is counted
//! (received or lost), weights reach the remote actors, a SIGKILLed bridge is restarted and
//! reconnects while training goes on, a peer with wrong credentials is refused, an actor
//! host (local or served completions) ends with the head's learner, and no files are left in
//! /dev/shm.
//!
//! Each test has its own prefixes and port, one compute thread per process, a run file
//! derived from configs/smoke.toml, and a watchdog per launch (no test asserts a time).

mod hosts;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use hosts::*;
use sscnav_common::ipc::RunPrefix;
use sscnav_tests::{bin_path, kill, run_bin, temp_dir};

#[test]
fn remote_actors_feed_the_learner_every_transition_is_counted_and_a_killed_bridge_reconnects() {
    let root = temp_dir("multihost-feed").unwrap();
    let port = free_port();
    let rf = run_file(&root, "mhfeed", &hosts_section(port), 1_000_000);
    let rfs = rf.to_str().unwrap();
    let mut head = Host::start(&root, "head", &["train", rfs, "--sample-s", "0.5"]);
    head.wait_listening(&root);
    let credentials = head.run_dir.join("bridge-credentials");
    let cred = credentials.to_str().unwrap().to_string();
    let mut remote = Host::start(
        &root,
        "remote",
        &[
            "actors",
            rfs,
            "--credentials",
            &cred,
            "--count",
            "2",
            "--first-id",
            "10",
        ],
    );
    // Transitions of both remote actors train the learner; the remote actors act with the
    // learner's broadcast weights (their heartbeats carry the weights' update counter).
    head.wait_until(
        &mut remote,
        "remote transitions reached the learner",
        |h, r| {
            remote_actor_ids(h) == vec![10, 11]
                && h.learner("transitions") > 40
                && h.learner("updates") >= 5
                && r.of_kind("actor").iter().any(|p| {
                    p["updates"]
                        .as_u64()
                        .is_some_and(|u| u != u64::MAX && u > 0)
                })
        },
    );
    assert_ne!(
        head.processes()
            .iter()
            .find(|p| p["kind"] == "actor")
            .and_then(|p| p["pid"].as_u64()),
        None
    );

    // SIGKILL the actor host's bridge: its launch restarts it, it reconnects, training goes on.
    let victim = remote.spawns_of("bridge")[0]["pid"].as_u64().unwrap();
    let before = head.learner("transitions");
    kill(&victim.to_string(), "KILL");
    let before_updates = head.learner("updates");
    head.wait_until(
        &mut remote,
        "the restarted bridge forwarding again",
        |h, r| {
            r.spawns_of("bridge").len() >= 2
                && h.learner("transitions") > before + 60
                && h.learner("updates") > before_updates + 5
        },
    );
    // The transitions published while no bridge listened are counted lost by the learner.
    head.wait_until(&mut remote, "the gap counted as lost", |h, _| {
        h.learner("lost") > 0
    });

    // Stop the actor host first: then every transition its actors published must be
    // received or counted lost by the learner.
    remote.sigint();
    assert!(remote.wait_exit().success(), "{}", remote.output());
    let published = remote.accounting()["published"].as_u64().unwrap();
    assert!(published > 100, "{}", remote.accounting());
    let mut last = (0, 0);
    let mut stable_since = Instant::now();
    loop {
        let now = (head.learner("transitions"), head.learner("lost"));
        if now != last {
            last = now;
            stable_since = Instant::now();
        } else if stable_since.elapsed() > Duration::from_secs(4) {
            break;
        }
        std::thread::sleep(Duration::from_millis(250));
    }
    head.sigint();
    assert!(head.wait_exit().success(), "{}", head.output());
    let acc = head.accounting();
    assert_eq!(acc["published"].as_u64(), Some(published), "head {acc}");
    assert_eq!(
        acc["unaccounted"], 0,
        "every remote transition received or lost: {acc}"
    );
    assert!(acc["lost"].as_u64().unwrap() > 0, "{acc}");
    head.assert_clean();
    remote.assert_clean();
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn wrong_credentials_are_refused_and_an_actor_host_ends_with_the_head() {
    let root = temp_dir("multihost-auth").unwrap();
    let port = free_port();
    let rf = run_file(
        &root,
        "mhauth",
        &format!("{}compression = false\n", hosts_section(port)),
        30,
    );
    let rfs = rf.to_str().unwrap();
    let mut head = Host::start(&root, "head", &["train", rfs, "--sample-s", "0.5"]);
    head.wait_listening(&root);
    let credentials = head.run_dir.join("bridge-credentials");
    let (user, password) = {
        let t = std::fs::read_to_string(&credentials).unwrap();
        let (u, p) = t.trim().split_once(':').unwrap();
        (u.to_string(), p.to_string())
    };
    let endpoint = format!("tcp/127.0.0.1:{port}");
    for (case, text) in [
        ("wrong password", format!("{user}:{password}x\n")),
        ("unknown user", format!("intruder:{password}\n")),
    ] {
        let file = root.join("wrong-credentials");
        std::fs::write(&file, text).unwrap();
        let prefix = RunPrefix::unique("mhwrong");
        let out = Command::new(bin_path("launch").unwrap())
            .args(["bridge", "--side", "actors", "--run", "mhauth", "--prefix"])
            .arg(prefix.as_str())
            .args(["--endpoint", &endpoint, "--credentials"])
            .arg(&file)
            .env("RAYON_NUM_THREADS", "1")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success(),
            "{case}: the bridge was let in: {stderr}"
        );
        assert!(
            stderr.contains("could not connect to the head at")
                && stderr.contains(&endpoint)
                && !stderr.contains(&password),
            "{case}: {stderr}"
        );
        let _ = sscnav_common::ipc::remove_run_files(&prefix);
    }
    assert_eq!(head.learner("transitions"), 0, "nothing came in");

    // The right credentials: the actor host (with a completion server of its own) trains
    // the head's learner to its budget and ends by itself when the learner does.
    let cred = credentials.to_str().unwrap().to_string();
    let mut remote = Host::start(
        &root,
        "remote",
        &[
            "actors",
            rfs,
            "--credentials",
            &cred,
            "--count",
            "1",
            "--first-id",
            "3",
            "--actor-completion",
            "served",
        ],
    );
    assert!(head.wait_exit().success(), "{}", head.output());
    assert!(
        remote.wait_exit().success(),
        "{}\n{}",
        remote.output(),
        remote.log("bridge")
    );
    assert!(
        remote
            .events()
            .iter()
            .any(|e| e["event"] == "stopped" && e["reason"] == "finished"),
        "the actor host ended with the learner: {}",
        remote.output()
    );
    let acc = head.accounting();
    assert!(acc["received"].as_u64().unwrap() > 0, "{acc}");
    assert!(
        remote.log("completion-server").contains("serving"),
        "{}",
        remote.log("completion-server")
    );
    head.assert_clean();
    remote.assert_clean();
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn the_endpoint_on_the_command_line_needs_no_hosts_section_and_configuration_errors_are_not_restarted()
 {
    let root = temp_dir("multihost-cli").unwrap();
    let port = free_port();
    // The README's second way: no [hosts] section, every actor on another host
    // (actors.count = 0), the endpoint on both command lines.
    let rf = run_file(&root, "mhcli", "", 30);
    let rfs = rf.to_str().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut head = Host::start(
        &root,
        "head",
        &["train", rfs, "--listen", &endpoint, "--sample-s", "0.5"],
    );
    head.wait_listening(&root);
    let cred = head.run_dir.join("bridge-credentials");
    let cred = cred.to_str().unwrap().to_string();

    // Genuinely wrong ids are still refused, once, before anything starts: with actors.count
    // = 2 ids 0 and 1 are the head's.
    let two = variant(&rf, "two-on-the-head.toml", "count = 0", "count = 2");
    let mut clash = Host::start(
        &root,
        "clash",
        &[
            "actors",
            two.to_str().unwrap(),
            "--connect",
            &endpoint,
            "--credentials",
            &cred,
            "--first-id",
            "1",
            "--count",
            "2",
        ],
    );
    let status = clash.wait_exit();
    let out = clash.output();
    assert_eq!(status.code(), Some(78), "{out}");
    assert!(
        out.contains("--first-id 1") && out.contains("0..2") && out.contains("start at 2"),
        "{out}"
    );
    assert!(clash.events().is_empty(), "nothing started: {out}");
    // An actor started by hand outside the head's ids, without --actor-host, refuses too.
    let out = Command::new(bin_path("actor").unwrap())
        .args(["run", "--run-file", two.to_str().unwrap(), "--run-dir"])
        .arg(root.join("by-hand"))
        .args(["--prefix", RunPrefix::unique("mhhand").as_str()])
        .args(["--actor-id", "5", "--threads", "1"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{stderr}");
    assert!(
        stderr.contains("--actor-id 5") && stderr.contains("actors.count = 2"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");

    // A child's configuration error (completion weights that are no checkpoint: every
    // restart would meet them again) ends its `launch actors` at the first exit, with the
    // child's message, instead of a crash loop.
    let garbage = root.join("not-a-checkpoint.safetensors");
    std::fs::write(&garbage, b"this is not a safetensors file").unwrap();
    let weights = root.join("completion.safetensors");
    let bad = variant(
        &rf,
        "bad-weights.toml",
        &format!("weights = {:?}", weights.display().to_string()),
        &format!("weights = {:?}", garbage.display().to_string()),
    );
    let mut broken = Host::start(
        &root,
        "broken",
        &[
            "actors",
            bad.to_str().unwrap(),
            "--connect",
            &endpoint,
            "--credentials",
            &cred,
            "--first-id",
            "200",
            "--count",
            "1",
        ],
    );
    let status = broken.wait_exit();
    let out = broken.output();
    assert_eq!(status.code(), Some(78), "{out}");
    assert!(
        out.contains("actor-200 refused its configuration")
            && out.contains("not-a-checkpoint.safetensors"),
        "{out}"
    );
    assert_eq!(
        broken.spawns_of("actor-200").len(),
        1,
        "never restarted: {out}"
    );
    assert!(
        !broken.events().iter().any(|e| e["event"] == "restart"),
        "{out}"
    );
    broken.assert_clean();

    // The right command line: remote actors 100 and 101 train the head's learner to its
    // budget, and the actor host ends with it.
    let mut remote = Host::start(
        &root,
        "remote",
        &[
            "actors",
            rfs,
            "--connect",
            &endpoint,
            "--credentials",
            &cred,
            "--first-id",
            "100",
            "--count",
            "2",
        ],
    );
    assert!(head.wait_exit().success(), "{}", head.output());
    assert_eq!(remote_actor_ids(&head), vec![100, 101], "{}", head.output());
    assert!(
        remote.wait_exit().success(),
        "{}\n{}",
        remote.output(),
        remote.log("bridge")
    );
    assert!(
        remote
            .events()
            .iter()
            .any(|e| e["event"] == "stopped" && e["reason"] == "finished"),
        "the actor host ended with the learner: {}",
        remote.output()
    );
    for id in [100, 101] {
        assert_eq!(
            remote.spawns_of(&format!("actor-{id}")).len(),
            1,
            "actor-{id} ran once: {}",
            remote.log(&format!("actor-{id}"))
        );
    }
    let acc = head.accounting();
    assert!(acc["received"].as_u64().unwrap() > 0, "{acc}");
    assert!(head.learner("updates") >= 30, "{acc}");
    head.assert_clean();
    remote.assert_clean();
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn over_tls_an_actor_host_with_its_run_s_certificate_trains_the_learner() {
    let root = temp_dir("multihost-tls").unwrap();
    let port = free_port();
    let rf = run_file(&root, "mhtls", "", 30);
    let rfs = rf.to_str().unwrap();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let mut head = Host::start(
        &root,
        "head",
        &["train", rfs, "--listen", &endpoint, "--sample-s", "0.5"],
    );
    head.wait_listening(&root);
    let tls = head.run_dir.join("tls");
    assert!(
        !head.run_dir.join("bridge-credentials").exists(),
        "no password over TLS"
    );
    let mode = |p: &Path| {
        use std::os::unix::fs::PermissionsExt;
        std::fs::metadata(p).unwrap().permissions().mode() & 0o777
    };
    for f in ["ca.pem", "ca-key.pem", "cert.pem", "key.pem"] {
        assert_eq!(mode(&tls.join(f)), 0o600, "{f}");
    }

    // The head issues the actor host its certificate.
    let certs = root.join("certs");
    let out = run_bin(
        "launch",
        &[
            "certs",
            head.run_dir.to_str().unwrap(),
            "--host",
            "remote-1",
            "--out",
            certs.to_str().unwrap(),
        ],
    )
    .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(mode(&certs.join("key.pem")), 0o600);
    assert!(
        !certs.join("ca-key.pem").exists(),
        "the authority's key stays on the head"
    );

    // Files that cannot work are refused before anything starts (exit code 78): a password
    // for a tls/ endpoint, and the head's own (server) certificate as a host's.
    let wrong = root.join("server-cert");
    std::fs::create_dir_all(&wrong).unwrap();
    for f in ["ca.pem", "cert.pem", "key.pem"] {
        std::fs::copy(tls.join(f), wrong.join(f)).unwrap();
    }
    for (case, extra, says) in [
        (
            "a password",
            ["--credentials", "/dev/null"],
            "--credentials is for a tcp/ endpoint",
        ),
        (
            "a server's certificate",
            ["--certs", wrong.to_str().unwrap()],
            "the other end of the link",
        ),
    ] {
        let mut args = vec![
            "actors",
            rfs,
            "--connect",
            &endpoint,
            "--first-id",
            "100",
            "--count",
            "1",
        ];
        args.extend(extra);
        let mut refused = Host::start(&root, "refused", &args);
        let status = refused.wait_exit();
        let out = refused.output();
        assert_eq!(status.code(), Some(78), "{case}: {out}");
        assert!(out.contains(says), "{case}: {out}");
        assert!(
            refused.events().is_empty(),
            "{case}: nothing started: {out}"
        );
    }

    let mut remote = Host::start(
        &root,
        "remote",
        &[
            "actors",
            rfs,
            "--connect",
            &endpoint,
            "--certs",
            certs.to_str().unwrap(),
            "--first-id",
            "100",
            "--count",
            "1",
        ],
    );
    assert!(head.wait_exit().success(), "{}", head.output());
    assert!(
        remote.wait_exit().success(),
        "{}\n{}",
        remote.output(),
        remote.log("bridge")
    );
    assert_eq!(remote_actor_ids(&head), vec![100], "{}", head.output());
    assert!(
        remote
            .events()
            .iter()
            .any(|e| e["event"] == "stopped" && e["reason"] == "finished"),
        "{}",
        remote.output()
    );
    assert!(head.accounting()["received"].as_u64().unwrap() > 0);
    // No key was ever printed.
    let key = std::fs::read_to_string(certs.join("key.pem")).unwrap();
    let body: String = key.lines().filter(|l| !l.starts_with("-----")).collect();
    for text in [
        head.output(),
        remote.output(),
        head.log("bridge"),
        remote.log("bridge"),
    ] {
        assert!(
            !text.contains("PRIVATE KEY") && !text.contains(&body[..32]),
            "{text}"
        );
    }
    head.assert_clean();
    remote.assert_clean();
    let _ = std::fs::remove_dir_all(&root);
}
