//! A run across two real network namespaces of this machine: the head (`launch train
//! --listen`) in one, an actor host (`launch actors --connect`) in the other, joined by a
//! veth pair (traffic only between the two namespaces' addresses). The link goes down for
//! 20 s (`ip link set … down`, then up): the actor host's bridge loses the head, exits and
//! is restarted, reconnects when the link is back, training goes on, and at the end the
//! learner's received + lost equals what the actor host published, exactly.
//!
//! Needs root and `ip netns`; skips with a message where either is missing.

mod hosts;

use std::process::Command;
use std::time::{Duration, Instant};

use hosts::*;
use sscnav_tests::temp_dir;

/// `ip ARGS…`: whether it succeeded, and its error output.
fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// Two namespaces joined by a veth pair; removed (with the pair) when dropped.
struct Link {
    head_ns: String,
    actors_ns: String,
    head_if: String,
    head_addr: String,
}

impl Link {
    fn make() -> Result<Link, String> {
        let id = std::process::id();
        let net = id % 250 + 1;
        let link = Link {
            head_ns: format!("sscnav-h{id}"),
            actors_ns: format!("sscnav-a{id}"),
            head_if: format!("vh{id}"),
            head_addr: format!("10.213.{net}.1"),
        };
        let actors_if = format!("va{id}");
        ip(&["netns", "add", &link.head_ns])?;
        ip(&["netns", "add", &link.actors_ns])?;
        let (h, a) = (link.head_ns.as_str(), link.actors_ns.as_str());
        ip(&[
            "link",
            "add",
            &link.head_if,
            "type",
            "veth",
            "peer",
            "name",
            &actors_if,
        ])?;
        ip(&["link", "set", &link.head_if, "netns", h])?;
        ip(&["link", "set", &actors_if, "netns", a])?;
        let (ha, aa) = (
            format!("{}/24", link.head_addr),
            format!("10.213.{net}.2/24"),
        );
        ip(&["-n", h, "addr", "add", &ha, "dev", &link.head_if])?;
        ip(&["-n", a, "addr", "add", &aa, "dev", &actors_if])?;
        for (ns, dev) in [(h, link.head_if.as_str()), (a, actors_if.as_str())] {
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(link)
    }

    fn set_head_link(&self, state: &str) {
        ip(&["-n", &self.head_ns, "link", "set", &self.head_if, state]).unwrap();
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        let _ = ip(&["netns", "del", &self.head_ns]);
        let _ = ip(&["netns", "del", &self.actors_ns]);
    }
}

#[test]
fn a_20_s_partition_between_namespaces_is_survived_and_every_transition_is_accounted() {
    // Root, read from /proc (the tests crate has no libc binding).
    let root_user = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("Uid:"))
                .and_then(|l| l.split_whitespace().nth(2).map(|u| u == "0"))
        })
        .unwrap_or(false);
    if !root_user {
        eprintln!("skipping: network namespaces need root (ip netns add)");
        return;
    }
    let link = match Link::make() {
        Ok(l) => l,
        Err(e) => {
            eprintln!("skipping: cannot make network namespaces here: {e}");
            return;
        }
    };
    let root = temp_dir("netns-partition").unwrap();
    let rf = run_file(&root, "nspart", "", 1_000_000);
    let rfs = rf.to_str().unwrap();
    let endpoint = format!("tcp/{}:7447", link.head_addr);
    let mut head = Host::start_in(
        Some(&link.head_ns),
        &root,
        "head",
        &["train", rfs, "--listen", &endpoint, "--sample-s", "0.5"],
    );
    head.wait_listening(&root);
    let cred = head.run_dir.join("bridge-credentials");
    let mut remote = Host::start_in(
        Some(&link.actors_ns),
        &root,
        "remote",
        &[
            "actors",
            rfs,
            "--connect",
            &endpoint,
            "--credentials",
            cred.to_str().unwrap(),
            "--first-id",
            "100",
            "--count",
            "1",
        ],
    );
    head.wait_until(&mut remote, "transitions across the veth pair", |h, _| {
        h.learner("transitions") > 40
    });

    // 20 s without a link: the actor host's bridge loses the head and is restarted.
    link.set_head_link("down");
    let down = Instant::now();
    while down.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(200));
        assert!(
            head.running() && remote.running(),
            "a launch ended during the partition"
        );
    }
    link.set_head_link("up");
    let before = head.learner("transitions");
    head.wait_until(&mut remote, "the actor host reconnected", |h, r| {
        r.spawns_of("bridge").len() >= 2 && h.learner("transitions") > before + 40
    });
    let updates = head.learner("updates");
    head.wait_until(&mut remote, "training going on", |h, _| {
        h.learner("updates") > updates
    });

    // Stop the actor host, then the head once its learner has seen everything.
    remote.sigint();
    assert!(remote.wait_exit().success(), "{}", remote.output());
    let published = remote.accounting()["published"].as_u64().unwrap();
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
    eprintln!(
        "partition of 20 s: {published} published = {} received + {} lost, bridge spawns on the actor host: {}",
        acc["received"],
        acc["lost"],
        remote.spawns_of("bridge").len()
    );
    assert_eq!(acc["published"].as_u64(), Some(published), "head {acc}");
    assert_eq!(acc["unaccounted"], 0, "received + lost = published: {acc}");
    assert!(
        acc["lost"].as_u64().unwrap() > 0,
        "the partition lost some: {acc}"
    );
    head.assert_clean();
    remote.assert_clean();
    drop(link);
    let _ = std::fs::remove_dir_all(&root);
}
