//! `compose.yaml` (Postgres and three replicas) is checked against the server it configures: every
//! environment variable it sets is one `taskplace serve` reads, every flag it passes exists, the
//! replicas share the Postgres service's database, have distinct ids and health checks.

use std::collections::BTreeSet;
use std::process::Command;

use serde_json::Value;

fn help(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_taskplace"))
        .args(args)
        .arg("--help")
        .output()
        .expect("the binary runs");
    assert!(out.status.success());
    String::from_utf8(out.stdout).unwrap()
}

/// The `[env: NAME=…]` names and the `--flags` of a subcommand's help.
fn names(help: &str) -> (BTreeSet<String>, BTreeSet<String>) {
    let mut env = BTreeSet::new();
    let mut flags = BTreeSet::new();
    for (i, _) in help.match_indices("[env: ") {
        let rest = &help[i + 6..];
        let end = rest.find(['=', ']']).unwrap();
        env.insert(rest[..end].to_string());
    }
    for word in help.split_whitespace() {
        if let Some(f) = word.strip_prefix("--") {
            let f: String = f
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
                .collect();
            flags.insert(format!("--{f}"));
        }
    }
    (env, flags)
}

#[test]
fn compose_file_matches_the_servers_flags() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/compose.yaml")).unwrap();
    let compose: Value = yaml_serde::from_str(&text).expect("compose.yaml parses");
    let (serve_env, serve_flags) = names(&help(&["serve"]));
    let (_, check_flags) = names(&help(&["healthcheck"]));
    assert!(serve_env.contains("TASKPLACE_LEASE_TTL") && serve_flags.contains("--lease-ttl"));

    let services = compose["services"].as_object().expect("services");
    let pg = &services["postgres"];
    assert!(pg["image"].as_str().unwrap().starts_with("postgres:"));
    let pg_env = &pg["environment"];
    let pg_check: Vec<&str> = pg["healthcheck"]["test"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(pg_check[..2], ["CMD", "pg_isready"]);
    let want_url = format!(
        "postgres://{}:{}@postgres:5432/{}",
        pg_env["POSTGRES_USER"].as_str().unwrap(),
        pg_env["POSTGRES_PASSWORD"].as_str().unwrap(),
        pg_env["POSTGRES_DB"].as_str().unwrap()
    );

    let replicas: Vec<(&String, &Value)> = services.iter().filter(|(_, s)| s["command"][0] == "serve").collect();
    assert_eq!(replicas.len(), 3, "three replicas");
    let mut ids = BTreeSet::new();
    for (name, r) in replicas {
        let env = r["environment"]
            .as_object()
            .unwrap_or_else(|| panic!("{name}: environment map"));
        for key in env.keys() {
            assert!(
                serve_env.contains(key),
                "{name}: `taskplace serve` reads no {key}; it reads {serve_env:?}"
            );
        }
        for arg in r["command"].as_array().unwrap().iter().filter_map(|a| a.as_str()) {
            if arg.starts_with("--") {
                let flag = arg.split('=').next().unwrap();
                assert!(serve_flags.contains(flag), "{name}: no flag {flag}");
            }
        }
        assert_eq!(env["TASKPLACE_DATABASE_URL"], want_url.as_str(), "{name}");
        humantime::parse_duration(env["TASKPLACE_LEASE_TTL"].as_str().unwrap()).expect("a duration");
        env["TASKPLACE_MAX_ATTEMPTS"]
            .as_str()
            .unwrap()
            .parse::<u32>()
            .expect("a count");
        assert!(
            ids.insert(env["TASKPLACE_REPLICA_ID"].as_str().unwrap()),
            "{name}: replica ids differ"
        );
        assert_eq!(r["depends_on"]["postgres"]["condition"], "service_healthy", "{name}");
        let check: Vec<&str> = r["healthcheck"]["test"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        assert_eq!(check[..3], ["CMD", "taskplace", "healthcheck"], "{name}");
        for flag in check.iter().filter(|a| a.starts_with("--")) {
            assert!(check_flags.contains(*flag), "{name}: healthcheck has no {flag}");
        }
        assert_eq!(r["image"], "taskplace", "{name}: the image the Dockerfile builds");
    }
}
