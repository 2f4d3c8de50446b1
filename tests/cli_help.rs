//! The command line as a new user meets it: `--version` names the build, and every
//! subcommand's help ends with examples.

use std::process::Command;

fn dustcal(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_dustcal"))
        .args(args)
        .output()
        .expect("dustcal runs");
    assert!(out.status.success(), "dustcal {args:?}: {out:?}");
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn version_names_the_build_fingerprint() {
    let v = dustcal(&["--version"]);
    let want = format!(
        "dustcal {} (build fingerprint {})",
        env!("CARGO_PKG_VERSION"),
        dustcal::checkpoint::build_fingerprint()
    );
    assert_eq!(v.trim(), want);
}

#[test]
fn every_subcommand_help_has_examples() {
    for cmd in [
        &["run"][..],
        &["generate"],
        &["phi-nc"],
        &["sweep"],
        &["calibrate"],
        &["study", "accuracy"],
        &["report"],
        &["fit"],
        &["table"],
        &["sph"],
        &["sph", "compare"],
    ] {
        let mut args = cmd.to_vec();
        args.push("--help");
        let help = dustcal(&args);
        assert!(
            help.contains("Examples:\n  dustcal "),
            "dustcal {cmd:?} --help has no examples:\n{help}"
        );
    }
}

/// A missing file is named once with its OS error, not once per level of the error chain.
#[test]
fn a_missing_file_is_reported_once() {
    let dir = std::env::temp_dir().join(format!("dustcal-missing-{}", std::process::id()));
    let out_dir = dir.join("out");
    let out = out_dir.to_str().unwrap();
    for args in [
        &["run", "missing.toml", "--out", out][..],
        &["fit", "missing.csv"],
        &["sph", "missing.toml", "--out", out],
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_dustcal"))
            .args(args)
            .output()
            .unwrap();
        assert!(!o.status.success(), "{args:?} succeeded");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.matches("os error").count(), 1, "{args:?}: {err}");
        assert!(err.contains("missing."), "{args:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `run --threads N` runs on N worker threads (the summary says how many), and the same
/// bits come out as on the default pool; `--threads 0` is refused naming the flag.
#[test]
fn run_takes_a_thread_count() {
    let dir = std::env::temp_dir().join(format!("dustcal-cli-threads-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/cluster-ledger.toml");
    let mut summaries = Vec::new();
    for (n, sub) in [("1", "one"), ("2", "two")] {
        let out = dir.join(sub);
        dustcal(&[
            "run",
            scene,
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--threads",
            n,
        ]);
        let s: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
        assert_eq!(s["threads"].as_u64(), Some(n.parse().unwrap()));
        summaries.push(s);
    }
    for key in ["ledger_error_rel", "final_kinetic_energy_J", "contacts"] {
        assert_eq!(summaries[0][key], summaries[1][key], "{key}");
    }
    let out = Command::new(env!("CARGO_BIN_EXE_dustcal"))
        .args([
            "run",
            scene,
            "--out",
            dir.join("zero").to_str().unwrap(),
            "--threads",
            "0",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--threads"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
