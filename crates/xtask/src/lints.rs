//! The pure crates' clippy configuration: clippy reads only the nearest `clippy.toml` (it does
//! not merge it with the workspace one), so each pure crate carries a copy of the workspace
//! bans plus its own. This check keeps the copies complete.

use std::path::Path;

/// Directories under `crates/` that are shells (may read clocks and start threads).
pub const SHELL_CRATES: &[&str] = &["cli", "xtask", "web"];

/// What a pure crate bans beyond the workspace list (sans-IO: time passed in, no threads).
pub const PURE_BANS: &[&str] = &[
    "std::time::Instant::now",
    "std::time::SystemTime::now",
    "std::thread::spawn",
];

/// The `path = "..."` entries of a clippy.toml's `disallowed-methods` list.
pub fn disallowed_paths(toml: &str) -> Vec<String> {
    toml.lines()
        .filter(|l| !l.trim_start().starts_with('#'))
        .filter_map(|l| {
            let rest = &l[l.find("path = \"")? + "path = \"".len()..];
            Some(rest[..rest.find('"')?].to_string())
        })
        .collect()
}

/// The entries `crate_toml` lacks: every workspace entry and every [`PURE_BANS`] entry.
pub fn missing(workspace_toml: &str, crate_toml: &str) -> Vec<String> {
    let have = disallowed_paths(crate_toml);
    disallowed_paths(workspace_toml)
        .into_iter()
        .chain(PURE_BANS.iter().map(ToString::to_string))
        .filter(|p| !have.contains(p))
        .collect()
}

/// Fails when a pure crate under `crates/` has no clippy.toml or one missing a ban.
pub fn check_pure_configs(root: &Path) -> Result<(), String> {
    let read = |p: &Path| std::fs::read_to_string(p).map_err(|e| format!("cannot read {p:?}: {e}"));
    let workspace = read(&root.join("clippy.toml"))?;
    let dirs = std::fs::read_dir(root.join("crates")).map_err(|e| format!("crates/: {e}"))?;
    let mut problems = Vec::new();
    for dir in dirs.flatten() {
        let name = dir.file_name().to_string_lossy().into_owned();
        if SHELL_CRATES.contains(&name.as_str()) || !dir.path().join("Cargo.toml").exists() {
            continue;
        }
        let path = dir.path().join("clippy.toml");
        if !path.exists() {
            problems.push(format!(
                "crates/{name} has no clippy.toml (copy crates/geometry/clippy.toml)"
            ));
            continue;
        }
        let lacks = missing(&workspace, &read(&path)?);
        if !lacks.is_empty() {
            problems.push(format!(
                "crates/{name}/clippy.toml lacks {}",
                lacks.join(", ")
            ));
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(format!("pure crates' clippy.toml: {}", problems.join("; ")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_missing_bans() {
        let ws = "disallowed-methods = [\n    { path = \"f64::sin\", reason = \"x\" },\n]\n";
        let full = format!(
            "{}{}",
            ws,
            PURE_BANS
                .iter()
                .map(|p| format!("{{ path = \"{p}\" }}\n"))
                .collect::<String>()
        );
        assert!(missing(ws, &full).is_empty());
        assert_eq!(missing(ws, ws), PURE_BANS.to_vec());
        let commented = full.replace("{ path = \"f64::sin\"", "# { path = \"f64::sin\"");
        assert_eq!(missing(ws, &commented), vec!["f64::sin".to_string()]);
    }

    #[test]
    fn the_repository_configs_are_complete() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        check_pure_configs(&root).unwrap();
    }
}
