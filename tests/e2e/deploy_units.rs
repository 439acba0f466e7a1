//! The systemd units in `deploy/` pass `systemd-analyze verify` with no warning (it would exit 0
//! on an unknown key, so its output must be empty too). The check needs ExecStart's binary to
//! exist, so the units are verified with it pointing at `/usr/bin/true`; nothing else changes.

use std::path::Path;
use std::process::Command;

#[test]
fn the_unit_files_verify_cleanly() {
    let deploy = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy");
    let dir = tempfile::tempdir().unwrap();
    let mut units = Vec::new();
    for name in ["asterism-server.service", "asterism-edge.service"] {
        let text = std::fs::read_to_string(deploy.join(name)).unwrap();
        let mut replaced = 0;
        let rewritten: Vec<String> = text
            .lines()
            .map(|l| match l.strip_prefix("ExecStart=/usr/local/bin/") {
                Some(rest) => {
                    replaced += 1;
                    let args = rest.split_once(' ').map_or("", |(_, a)| a);
                    format!("ExecStart=/usr/bin/true {args}")
                }
                None => l.to_owned(),
            })
            .collect();
        assert_eq!(replaced, 1, "{name} has one ExecStart in /usr/local/bin");
        let path = dir.path().join(name);
        std::fs::write(&path, rewritten.join("\n") + "\n").unwrap();
        units.push(path);
    }
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .args(&units)
        .output()
        .expect("systemd-analyze runs (Debian: the systemd package)");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{text}");
    assert!(text.trim().is_empty(), "systemd-analyze warned:\n{text}");
}
