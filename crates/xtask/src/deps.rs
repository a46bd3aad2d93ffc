//! The dependency direction of ARCHITECTURE.md, checked on `cargo metadata`: nothing pure
//! points up to a shell, and the procedure never knows the twin (`sim` drives the
//! procedure, not the other way round).
//!
//! Every workspace package not in [`SHELL_PACKAGES`] is pure. Dev-dependencies count too:
//! a pure crate's tests build its dependencies, and a dev-dependency of `procedure` on
//! `sim` would bring the cycle back through the tests.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::path::Path;
use std::process::Command;

/// Packages that are shells (may touch sockets, files, clocks, threads, the DOM); no pure
/// package may depend on them.
pub const SHELL_PACKAGES: &[&str] = &["tcpcal-bridge", "tcpcal-cli", "tcpcal-web", "xtask"];

/// Dependencies forbidden between pure packages, directly or through the normal
/// dependencies of the packages in between: (from, to, why).
pub const FORBIDDEN: &[(&str, &str, &str)] = &[(
    "tcpcal-procedure",
    "tcpcal-sim",
    "the procedure never knows the twin: `sim` drives the procedure (its driver and studies live there)",
)];

/// How a package depends on another (`kind` in `cargo metadata`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Kind {
    /// `[dependencies]`.
    Normal,
    /// `[build-dependencies]`.
    Build,
    /// `[dev-dependencies]`.
    Dev,
}

impl Kind {
    fn describe(self) -> &'static str {
        match self {
            Kind::Normal => "dependency",
            Kind::Build => "build-dependency",
            Kind::Dev => "dev-dependency",
        }
    }
}

/// Workspace packages and their dependencies on each other, by package name.
pub type Graph = BTreeMap<String, BTreeSet<(String, Kind)>>;

/// The workspace graph from the JSON of `cargo metadata --format-version 1 --no-deps`
/// (`packages[].dependencies`; dependencies outside the workspace are left out).
pub fn graph(metadata_json: &str) -> Result<Graph, String> {
    let v: serde_json::Value = serde_json::from_str(metadata_json)
        .map_err(|e| format!("cargo metadata printed no JSON: {e}"))?;
    let packages = v["packages"]
        .as_array()
        .ok_or("cargo metadata has no packages[]")?;
    let names: BTreeSet<&str> = packages.iter().filter_map(|p| p["name"].as_str()).collect();
    let mut g = Graph::new();
    for p in packages {
        let name = p["name"].as_str().ok_or("a package without a name")?;
        let deps = p["dependencies"]
            .as_array()
            .map(Vec::as_slice)
            .unwrap_or(&[]);
        let mut edges = BTreeSet::new();
        for d in deps {
            let Some(dep) = d["name"].as_str().filter(|n| names.contains(n)) else {
                continue;
            };
            let kind = match d["kind"].as_str() {
                None => Kind::Normal,
                Some("build") => Kind::Build,
                Some("dev") => Kind::Dev,
                Some(other) => return Err(format!("{name} -> {dep}: unknown kind {other:?}")),
            };
            edges.insert((dep.to_string(), kind));
        }
        g.insert(name.to_string(), edges);
    }
    Ok(g)
}

/// Every breach of the dependency direction in `g`, each naming the offending edge.
pub fn violations(g: &Graph) -> Vec<String> {
    let is_shell = |n: &str| SHELL_PACKAGES.contains(&n);
    let mut out = Vec::new();
    for (name, deps) in g {
        if is_shell(name) {
            continue;
        }
        for (dep, kind) in deps {
            if is_shell(dep) {
                out.push(format!(
                    "{name} -> {dep} ({}): {name} is pure and {dep} is a shell; pure crates \
                     must not depend on {}; move what they share into a pure crate",
                    kind.describe(),
                    SHELL_PACKAGES.join(", ")
                ));
            }
        }
    }
    for (from, to, why) in FORBIDDEN {
        if let Some(path) = path_between(g, from, to) {
            out.push(format!("{path}: {from} must not depend on {to}: {why}"));
        }
    }
    out
}

/// The first path from `from` to `to` (any kind for `from`'s own dependencies, normal and
/// build beyond: what building `from` and its tests compiles), written `a -> b (kind) -> c`.
fn path_between(g: &Graph, from: &str, to: &str) -> Option<String> {
    let mut came_from: BTreeMap<&str, (&str, Kind)> = BTreeMap::new();
    let mut queue = VecDeque::from([from]);
    while let Some(n) = queue.pop_front() {
        for (dep, kind) in g.get(n).into_iter().flatten() {
            if *kind == Kind::Dev && n != from {
                continue;
            }
            if dep == from || came_from.contains_key(dep.as_str()) {
                continue;
            }
            came_from.insert(dep, (n, *kind));
            if dep == to {
                let mut hops = vec![to.to_string()];
                let mut at = to;
                while let Some((prev, kind)) = came_from.get(at) {
                    hops.push(format!("{prev} -({})->", kind.describe()));
                    at = prev;
                }
                hops.reverse();
                return Some(hops.join(" "));
            }
            queue.push_back(dep);
        }
    }
    None
}

/// Runs `cargo metadata` in `root` and fails with every breach of the dependency direction.
pub fn check_dependency_direction(root: &Path) -> Result<(), String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string());
    let out = Command::new(cargo)
        .current_dir(root)
        .args(["metadata", "--format-version", "1", "--no-deps"])
        .output()
        .map_err(|e| format!("cannot run cargo metadata: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "cargo metadata failed: {}",
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let g = graph(&String::from_utf8_lossy(&out.stdout))?;
    let problems = violations(&g);
    if problems.is_empty() {
        Ok(())
    } else {
        Err(format!("dependency direction: {}", problems.join("; ")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fixture package: its name and its dependencies with their `kind` (None: normal).
    type Package = (
        &'static str,
        &'static [(&'static str, Option<&'static str>)],
    );

    /// A workspace as `cargo metadata --no-deps` prints it, cut to what the check reads.
    fn metadata(packages: &[Package]) -> String {
        let packages: Vec<serde_json::Value> = packages
            .iter()
            .map(|(name, deps)| {
                let deps: Vec<serde_json::Value> = deps
                    .iter()
                    .map(|(d, kind)| serde_json::json!({ "name": d, "kind": kind, "req": "*" }))
                    .chain([serde_json::json!({ "name": "serde", "kind": null, "req": "1" })])
                    .collect();
                serde_json::json!({ "name": name, "version": "0.1.0", "dependencies": deps })
            })
            .collect();
        serde_json::json!({ "packages": packages, "version": 1 }).to_string()
    }

    fn check(packages: &[Package]) -> Vec<String> {
        violations(&graph(&metadata(packages)).unwrap())
    }

    const GOOD: &[Package] = &[
        ("tcpcal-geometry", &[]),
        ("tcpcal-procedure", &[("tcpcal-geometry", None)]),
        (
            "tcpcal-sim",
            &[("tcpcal-procedure", None), ("tcpcal-geometry", None)],
        ),
        (
            "tcpcal-cli",
            &[("tcpcal-sim", None), ("tcpcal-procedure", None)],
        ),
        (
            "tcpcal-bridge",
            &[("tcpcal-sim", None), ("tcpcal-cli", Some("dev"))],
        ),
        ("xtask", &[]),
    ];

    #[test]
    fn the_architecture_s_direction_passes() {
        assert_eq!(check(GOOD), Vec::<String>::new());
        // Outside-the-workspace dependencies are not part of the graph.
        let g = graph(&metadata(GOOD)).unwrap();
        assert!(g["tcpcal-sim"].iter().all(|(d, _)| d != "serde"));
    }

    #[test]
    fn a_pure_crate_on_a_shell_is_named_with_its_kind() {
        let mut bad = GOOD.to_vec();
        bad[0] = ("tcpcal-geometry", &[("tcpcal-web", Some("dev"))]);
        bad.push(("tcpcal-web", &[]));
        let v = check(&bad);
        assert_eq!(v.len(), 1, "{v:?}");
        assert!(
            v[0].starts_with("tcpcal-geometry -> tcpcal-web (dev-dependency)"),
            "{}",
            v[0]
        );
        let mut bad = GOOD.to_vec();
        bad[1] = ("tcpcal-procedure", &[("tcpcal-bridge", None)]);
        let v = check(&bad);
        assert!(v[0].contains("tcpcal-procedure -> tcpcal-bridge (dependency)"));
        assert!(v[0].contains("is a shell"));
    }

    #[test]
    fn procedure_on_sim_is_refused_directly_through_tests_or_in_between() {
        let mut bad = GOOD.to_vec();
        bad[1] = ("tcpcal-procedure", &[("tcpcal-sim", Some("dev"))]);
        let v = check(&bad);
        assert_eq!(v.len(), 1, "{v:?}");
        assert!(
            v[0].starts_with("tcpcal-procedure -(dev-dependency)-> tcpcal-sim: "),
            "{}",
            v[0]
        );
        assert!(v[0].contains("never knows the twin"));
        // Through a pure crate in between (a dev-dependency of it is not built for procedure).
        let mut via = GOOD.to_vec();
        via[1] = ("tcpcal-procedure", &[("tcpcal-calib", None)]);
        via.push(("tcpcal-calib", &[("tcpcal-sim", Some("dev"))]));
        assert_eq!(check(&via), Vec::<String>::new());
        via[6] = ("tcpcal-calib", &[("tcpcal-sim", Some("build"))]);
        let v = check(&via);
        assert_eq!(
            v[0].split(':').next(),
            Some("tcpcal-procedure -(dependency)-> tcpcal-calib -(build-dependency)-> tcpcal-sim"),
        );
    }

    #[test]
    fn bad_metadata_is_an_error_not_a_pass() {
        assert!(graph("not json").is_err());
        assert!(graph("{}").is_err());
    }

    #[test]
    fn the_shell_lists_agree() {
        for dir in crate::lints::SHELL_CRATES {
            let name = if *dir == "xtask" {
                "xtask".to_string()
            } else {
                format!("tcpcal-{dir}")
            };
            assert!(SHELL_PACKAGES.contains(&name.as_str()), "{name}");
        }
    }

    #[test]
    fn the_repository_follows_the_direction() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        check_dependency_direction(&root).unwrap();
    }
}
