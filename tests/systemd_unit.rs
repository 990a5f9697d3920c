//! The boundary with systemd: `systemd/roomsense.service`.
//!
//! The unit must keep the daemon's contract (notify + watchdog, restart on
//! failure, camera and sound groups, no network) and its sandbox must stay
//! tight: `systemd-analyze security --offline=true` must rate its overall
//! exposure at [`MAX_EXPOSURE`] or lower. Without `systemd-analyze` these
//! tests fail (install the `systemd` package, as `.ci/setup` does); they
//! never pass unchecked.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The ceiling for `systemd-analyze security`'s overall exposure (0 = fully
/// sandboxed, 10 = not sandboxed at all; systemd labels scores this low "SAFE").
const MAX_EXPOSURE: f64 = 1.0;

fn unit_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("systemd/roomsense.service")
}

fn unit_text() -> String {
    let path = unit_path();
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

fn systemd_analyze(args: &[&str]) -> Output {
    match Command::new("systemd-analyze").args(args).output() {
        Ok(output) => output,
        Err(err) => panic!(
            "cannot run `systemd-analyze {}`: {err}; install systemd \
             (apt-get install systemd, or run .ci/setup)",
            args.join(" ")
        ),
    }
}

/// `(section, key, value)` for every assignment, comments and blank lines
/// dropped, in file order (keys such as `DeviceAllow=` repeat).
fn assignments(unit: &str) -> Vec<(String, String, String)> {
    let mut section = String::new();
    let mut out = Vec::new();
    for line in unit.lines().map(str::trim) {
        if line.is_empty() || line.starts_with('#') || line.starts_with(';') {
            continue;
        }
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            section = name.to_owned();
        } else if let Some((key, value)) = line.split_once('=') {
            out.push((
                section.clone(),
                key.trim().to_owned(),
                value.trim().to_owned(),
            ));
        } else {
            panic!("not a unit file line: {line:?}");
        }
    }
    out
}

/// Every value of `[Service]`'s `key`.
fn service_values(key: &str) -> Vec<String> {
    assignments(&unit_text())
        .into_iter()
        .filter(|(s, k, _)| s == "Service" && k == key)
        .map(|(_, _, v)| v)
        .collect()
}

/// `[Service]`'s `key` is set exactly once, to `expected`.
fn check(key: &str, expected: &str) {
    assert_eq!(
        service_values(key),
        [expected],
        "{key}= in {}",
        unit_path().display()
    );
}

/// The number in "→ Overall exposure level for roomsense.service: 0.6 SAFE 😀".
fn overall_exposure(report: &str) -> Option<f64> {
    let line = report
        .lines()
        .find(|l| l.contains("Overall exposure level"))?;
    let (_, rest) = line.rsplit_once(": ")?;
    rest.split_whitespace().next()?.parse().ok()
}

#[test]
fn exposure_is_at_most_one() {
    let unit = unit_path();
    let output = systemd_analyze(&[
        "security",
        "--offline=true",
        "--no-pager",
        unit.to_str().unwrap(),
    ]);
    let report = String::from_utf8_lossy(&output.stdout);
    let exposure = overall_exposure(&report).unwrap_or_else(|| {
        panic!(
            "no overall exposure in `systemd-analyze security` output ({}):\n{report}\n{}",
            output.status,
            String::from_utf8_lossy(&output.stderr)
        )
    });
    println!("systemd-analyze security: overall exposure {exposure}");
    assert!(
        exposure <= MAX_EXPOSURE,
        "exposure {exposure} > {MAX_EXPOSURE}:\n{report}"
    );
}

#[test]
fn verify_finds_nothing_to_complain_about() {
    // verify insists that ExecStart= names an existing executable: check a
    // copy that points at the binary cargo just built, under the same name.
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("roomsense.service");
    let text = unit_text();
    assert!(text.contains("ExecStart=/usr/bin/roomsense "));
    let text = text.replace("/usr/bin/roomsense", env!("CARGO_BIN_EXE_roomsense"));
    std::fs::write(&copy, text).unwrap();

    let output = systemd_analyze(&["verify", "--man=no", copy.to_str().unwrap()]);
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        output.status.success() && said.trim().is_empty(),
        "{}:\n{said}",
        output.status
    );
}

#[test]
fn the_parser_reads_systemds_report_line() {
    let report = "  NAME  DESCRIPTION  EXPOSURE\n\
                  ✗ PrivateDevices=  Service potentially has access  0.2\n\
                  \n→ Overall exposure level for roomsense.service: 0.6 SAFE 😀\n";
    assert_eq!(overall_exposure(report), Some(0.6));
    assert_eq!(
        overall_exposure("→ Overall exposure level for x.service: 9.6 UNSAFE 😨"),
        Some(9.6)
    );
    assert_eq!(overall_exposure("nothing here"), None);
}

#[test]
fn notify_with_watchdog() {
    check("Type", "notify");
    check("NotifyAccess", "main");
    let watchdog = service_values("WatchdogSec");
    assert_eq!(watchdog.len(), 1, "WatchdogSec= set once: {watchdog:?}");
    let value = &watchdog[0];
    let secs: u64 = value
        .strip_suffix('s')
        .unwrap_or(value)
        .parse()
        .unwrap_or_else(|e| panic!("WatchdogSec={value}: {e}"));
    assert!(
        (2..=60).contains(&secs),
        "WatchdogSec={value}: pings at half of it"
    );
}

#[test]
fn restarts_on_failure() {
    check("Restart", "on-failure");
    assert_eq!(service_values("RestartSec").len(), 1, "RestartSec= set");
}

#[test]
fn runs_the_installed_binary_and_reloads_on_sighup() {
    check(
        "ExecStart",
        "/usr/bin/roomsense run --config /etc/roomsense/roomsense.toml",
    );
    check("ExecReload", "/bin/kill -HUP $MAINPID");
}

#[test]
fn camera_sound_and_buttons_through_groups_and_device_acl() {
    let groups = service_values("SupplementaryGroups").join(" ");
    let groups: Vec<&str> = groups.split_whitespace().collect();
    assert!(
        groups.contains(&"video") && groups.contains(&"audio") && groups.contains(&"input"),
        "SupplementaryGroups={groups:?}"
    );
    check("DevicePolicy", "closed");
    let allowed = service_values("DeviceAllow");
    for device in ["char-video4linux rw", "char-alsa rw", "char-input r"] {
        assert!(
            allowed.iter().any(|a| a == device),
            "DeviceAllow={device} missing: {allowed:?}"
        );
    }
}

#[test]
fn no_network() {
    check("PrivateNetwork", "yes");
    check("RestrictAddressFamilies", "AF_UNIX");
    check("IPAddressDeny", "any");
}

#[test]
fn state_and_runtime_directories() {
    check("StateDirectory", "roomsense");
    check("RuntimeDirectory", "roomsense");
    check("ProtectSystem", "strict");
}

#[test]
fn memory_descriptors_and_tasks_are_capped() {
    // Sized from measurement (see the comments in the unit): a runaway
    // (a leak, a reload storm, a flood of control connections) hits these
    // caps and the unit restarts, instead of the board swapping to death.
    check("MemoryMax", "384M");
    check("LimitNOFILE", "128");
    check("TasksMax", "32");
}

#[test]
fn runs_as_the_packages_user_whose_group_may_use_the_socket() {
    check("User", "roomsense");
    check("Group", "roomsense");
    let sysusers = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("systemd/roomsense.sysusers"),
    )
    .unwrap();
    assert!(
        sysusers.lines().any(|l| l.starts_with("u roomsense ")),
        "systemd/roomsense.sysusers makes no roomsense user: {sysusers}"
    );
}
