//! The tracker's settings as a user gives them: a TOML file through `--config`, flags on
//! top, and one validation that names the setting at fault; `config` shows the result.

use std::path::PathBuf;
use std::process::{Command, Output};

fn agent() -> Command {
    Command::new(env!("CARGO_BIN_EXE_strider-agent"))
}

/// A file in a fresh temporary folder (kept alive by the returned guard).
fn file(name: &str, text: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    std::fs::write(&path, text).unwrap();
    (dir, path)
}

/// `config` with these arguments, as JSON; panics with stderr when it fails.
fn config(args: &[&std::ffi::OsStr]) -> serde_json::Value {
    let o = agent().arg("config").args(args).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_toml_file_sets_the_settings_it_names_and_keeps_the_defaults_of_the_rest() {
    let defaults = config(&[]);
    let (_dir, path) = file(
        "tracker.toml",
        "engine = \"paper\"\n[stance]\nmin_stance_s = 0.06\n[heading]\ndeclination_rad = 0.1\n",
    );
    let c = config(&["--config".as_ref(), path.as_os_str()]);
    assert_eq!(c["engine"], "paper");
    assert_eq!(c["stance"]["min_stance_s"], 0.06);
    // --declination's default does not undo the file's declination
    assert_eq!(c["heading"]["declination_rad"], 0.1);
    assert_eq!(
        c["stance"]["threshold_rad_s"],
        defaults["stance"]["threshold_rad_s"]
    );
    assert_eq!(c["filter"], defaults["filter"]);
}

#[test]
fn a_flag_overrides_the_file() {
    let (_dir, path) = file("tracker.toml", "[stance]\nmin_stance_s = 0.06\n");
    let c = config(&[
        "--config".as_ref(),
        path.as_os_str(),
        "--min-stance".as_ref(),
        "0.08".as_ref(),
    ]);
    assert_eq!(c["stance"]["min_stance_s"], 0.08);
}

#[test]
fn a_value_out_of_range_in_the_file_is_refused_naming_the_setting_and_the_file() {
    let (_dir, path) = file("tracker.toml", "[heading]\ngain = 2.0\n");
    let o = agent()
        .arg("config")
        .arg("--config")
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("tracker.toml: the setting `heading.gain` = 2 is out of range: it must be between 0 and 1"),
        "{e}"
    );
    assert!(o.stdout.is_empty());
}

#[test]
fn an_unknown_setting_in_the_file_is_refused_not_ignored() {
    let (_dir, path) = file("tracker.toml", "[stance]\nmin_stanse_s = 0.06\n");
    let o = agent()
        .arg("config")
        .arg("--config")
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("`stance.min_stanse_s` is not one of the tracker's settings"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_file_that_is_not_toml_is_refused_with_its_line() {
    let (_dir, path) = file("tracker.toml", "[stance]\nmin_stance_s = = 1\n");
    let o = agent()
        .arg("config")
        .arg("--config")
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("is not TOML") && e.contains("line 2"), "{e}");
}

#[test]
fn the_settings_printed_as_toml_read_back_as_the_same_settings() {
    let o = agent()
        .args([
            "config",
            "--format",
            "toml",
            "--engine",
            "paper",
            "--min-stance",
            "0.05",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let (_dir, path) = file("tracker.toml", &String::from_utf8(o.stdout).unwrap());
    let back = config(&["--config".as_ref(), path.as_os_str()]);
    let direct = config(&[
        "--engine".as_ref(),
        "paper".as_ref(),
        "--min-stance".as_ref(),
        "0.05".as_ref(),
    ]);
    assert_eq!(back, direct);
    assert_eq!(back["engine"], "paper");
}

#[test]
fn settings_that_toml_cannot_hold_are_refused_rather_than_printed_wrong() {
    // off is the absence of the adaptive threshold, and TOML has no null to say it
    let o = agent()
        .args(["config", "--format", "toml", "--adaptive-stance", "off"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("TOML cannot hold these settings"),
        "{}",
        stderr(&o)
    );
    assert!(o.stdout.is_empty());
}

#[test]
fn an_inline_json_patch_still_works_through_the_environment() {
    let o = agent()
        .arg("config")
        .env("STRIDER_CONFIG", r#"{"stance":{"min_stance_s":0.05}}"#)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let c: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(c["stance"]["min_stance_s"], 0.05);
}
