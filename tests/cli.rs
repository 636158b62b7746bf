//! The command line, run as a user runs it.

use std::process::Command;

fn taskplace(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_taskplace"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

#[test]
fn robots_lists_and_shows_the_builtins() {
    let (ok, out, _) = taskplace(&["robots"]);
    assert!(ok);
    assert!(out.lines().any(|l| l.starts_with("puma560\t6 joints")));
    assert!(out.lines().any(|l| l.starts_with("scara\t4 joints")));
    let (ok, out, _) = taskplace(&["robots", "show", "scara"]);
    assert!(ok);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["joints"][2]["type"], "prismatic");
    let (ok, _, err) = taskplace(&["robots", "show", "kuka"]);
    assert!(!ok && err.contains("unknown robot `kuka`"), "{err}");
}

#[test]
fn evaluate_prints_objectives_and_samples() {
    let (ok, out, err) = taskplace(&["evaluate", "examples/experiment3.json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["feasible"], true);
    assert!((v["f1"].as_f64().unwrap() - 0.0537).abs() < 2e-4);
    assert_eq!(v["samples"].as_array().unwrap().len(), 54);
    assert_eq!(v["samples"][0]["q"].as_array().unwrap().len(), 6);
    assert!(v.get("reference").is_none());

    let (ok, out, err) = taskplace(&[
        "evaluate",
        "examples/experiment3.json",
        "--placement",
        "0.391,0.101,0.169,0.418",
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["placement"][0], 0.391);
    assert!((v["reference"]["f1"].as_f64().unwrap() - 0.0537).abs() < 2e-4);
    assert!(v["reference"]["f4"].as_f64().unwrap().is_finite());
}

#[test]
fn evaluate_scans_placements_in_input_order() {
    let dir = std::env::temp_dir().join(format!("taskplace-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("placements.txt");
    let xs = [
        "[0, 0, 0, 0]",
        "[0.1, 0.05, -0.1, 0.1]",
        "[0, 0.5, 0.5, 0.5]",
        "[-0.3, 0.1, 0.2, -0.2]",
    ];
    std::fs::write(&file, xs.join("\n") + "\n").unwrap();
    let (ok, out, err) = taskplace(&[
        "evaluate",
        "examples/experiment1.json",
        "--placements",
        file.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let lines: Vec<serde_json::Value> = out.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 4);
    for (line, x) in lines.iter().zip(xs) {
        let want: Vec<f64> = serde_json::from_str(x).unwrap();
        let got: Vec<f64> = serde_json::from_value(line["placement"].clone()).unwrap();
        assert_eq!(got, want);
        assert!(line.get("samples").is_none());
    }
    assert_eq!(lines[0]["feasible"], true);
    assert_eq!(lines[2]["feasible"], false);
    // The scan agrees with a single evaluation.
    let (_, single, _) = taskplace(&[
        "evaluate",
        "examples/experiment1.json",
        "--placement",
        "0.1,0.05,-0.1,0.1",
    ]);
    let single: serde_json::Value = serde_json::from_str(&single).unwrap();
    assert_eq!(single["f2"], lines[1]["f2"]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_jobs_are_refused_with_the_field() {
    let dir = std::env::temp_dir().join(format!("taskplace-cli-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("job.json");
    std::fs::write(
        &file,
        r#"{"robot": "scara", "task": {"points": [[0, 0.3, 0, -0.3], [0, 0.3, -0.1, -0.3]], "samples": 10}, "epsilon": 0.001}"#,
    )
    .unwrap();
    let (ok, _, err) = taskplace(&["evaluate", file.to_str().unwrap()]);
    assert!(!ok);
    assert!(
        err.contains("task.points[1][0]") && err.contains("strictly increasing"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
