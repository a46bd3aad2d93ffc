//! No import circle between the files of one crate (ARCHITECTURE.md: "no two files import
//! each other"; move the shared types down into their own file instead).
//!
//! Each source file under a crate's `src/` is a node; a file imports another when it names
//! an item of the other's module with a `crate::` or `super::` path (in a `use` or inline,
//! groups `{a, b::c}` included). A parent's plain `child::Item` paths are not edges: the
//! parent declares its children and owns them, while a child's `super::` is an import of
//! its parent. A path resolves to the deepest module of the crate it names, so
//! `super::state::Goal` is an edge to `state.rs` and `crate::Failure` one to `lib.rs`.
//! Comments and string literals are blanked out first; an inline `mod x { .. }` (a test
//! module, say) is part of its file, so its `super::*` is no edge at all.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Crates whose circles are known and being removed elsewhere, with the reason.
const EXEMPT: &[(&str, &str)] = &[];

/// A crate's source file: its path (for messages), its module path and its text.
#[derive(Debug, Clone)]
pub struct SourceFile {
    /// Path shown in messages, e.g. `crates/procedure/src/machine/stages.rs`.
    pub name: String,
    /// Module path inside the crate (`machine::stages` is `["machine", "stages"]`).
    pub module: Vec<String>,
    /// The file's text.
    pub text: String,
}

/// The module path of the file at `rel` (relative to `src/`): `lib.rs`/`main.rs` is the
/// root, `a.rs` and `a/mod.rs` are `a`, `a/b.rs` is `a::b`.
pub fn module_of(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    if let Some(last) = parts.pop() {
        let stem = last.strip_suffix(".rs").unwrap_or(&last).to_string();
        let is_root = parts.is_empty() && (stem == "lib" || stem == "main");
        if stem != "mod" && !is_root {
            parts.push(stem);
        }
    }
    parts
}

/// `text` with comments, string and character literals replaced by spaces (line breaks
/// kept), so that only code is read.
pub fn code_only(text: &str) -> String {
    let c: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    let blank = |out: &mut String, ch: char| out.push(if ch == '\n' { '\n' } else { ' ' });
    while i < c.len() {
        let next = c.get(i + 1).copied();
        if c[i] == '/' && next == Some('/') {
            while i < c.len() && c[i] != '\n' {
                blank(&mut out, c[i]);
                i += 1;
            }
        } else if c[i] == '/' && next == Some('*') {
            let mut depth = 0usize;
            while i < c.len() {
                if c[i] == '/' && c.get(i + 1) == Some(&'*') {
                    depth += 1;
                } else if c[i] == '*' && c.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    out.push_str("  ");
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                    continue;
                }
                blank(&mut out, c[i]);
                i += 1;
            }
        } else if c[i] == '"' || (c[i] == 'r' && matches!(next, Some('"' | '#'))) {
            i = skip_string(&c, i, &mut out);
        } else if c[i] == '\'' && is_char_literal(&c, i) {
            blank(&mut out, c[i]);
            i += 1;
            while i < c.len() && c[i] != '\'' {
                if c[i] == '\\' {
                    blank(&mut out, c[i]);
                    i += 1;
                }
                if i < c.len() {
                    blank(&mut out, c[i]);
                    i += 1;
                }
            }
            if i < c.len() {
                blank(&mut out, c[i]);
                i += 1;
            }
        } else {
            out.push(c[i]);
            i += 1;
        }
    }
    out
}

/// True when the `'` at `i` opens a character literal (not a lifetime or a label).
fn is_char_literal(c: &[char], i: usize) -> bool {
    matches!(
        (c.get(i + 1), c.get(i + 2)),
        (Some('\\'), _) | (Some(_), Some('\''))
    )
}

/// Blanks the (raw) string literal starting at `i` (a `r`, or the quote); returns the index
/// after it. An identifier ending in `r` before a quote cannot occur in valid Rust.
fn skip_string(c: &[char], mut i: usize, out: &mut String) -> usize {
    let raw = c[i] == 'r';
    let mut hashes = 0;
    if raw {
        out.push(' ');
        i += 1;
        while i < c.len() && c[i] == '#' {
            hashes += 1;
            out.push(' ');
            i += 1;
        }
        if c.get(i) != Some(&'"') {
            // `r#ident` (a raw identifier), not a string.
            return i;
        }
    }
    out.push(' ');
    i += 1;
    while i < c.len() {
        if !raw && c[i] == '\\' {
            out.push(' ');
            i += 1;
            if i < c.len() {
                out.push(if c[i] == '\n' { '\n' } else { ' ' });
                i += 1;
            }
            continue;
        }
        if c[i] == '"' && (0..hashes).all(|k| c.get(i + 1 + k) == Some(&'#')) {
            for _ in 0..=hashes {
                out.push(' ');
            }
            return i + 1 + hashes;
        }
        out.push(if c[i] == '\n' { '\n' } else { ' ' });
        i += 1;
    }
    i
}

/// The code's tokens: identifiers, `::`, and single punctuation characters.
fn tokens(code: &str) -> Vec<String> {
    let c: Vec<char> = code.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < c.len() {
        if c[i].is_alphanumeric() || c[i] == '_' {
            let start = i;
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                i += 1;
            }
            out.push(c[start..i].iter().collect());
        } else if c[i] == ':' && c.get(i + 1) == Some(&':') {
            out.push("::".into());
            i += 2;
        } else {
            if !c[i].is_whitespace() {
                out.push(c[i].to_string());
            }
            i += 1;
        }
    }
    out
}

/// Reads the path (with groups) whose segments continue at `t[*i]`, after `prefix`; pushes
/// every complete path to `out` and leaves `*i` after it.
fn read_path(t: &[String], i: &mut usize, prefix: Vec<String>, out: &mut Vec<Vec<String>>) {
    let mut path = prefix;
    loop {
        if t.get(*i).map(String::as_str) != Some("::") {
            out.push(path);
            return;
        }
        *i += 1;
        match t.get(*i).map(String::as_str) {
            Some("{") => {
                *i += 1;
                while *i < t.len() && t[*i] != "}" {
                    if t[*i] == "," {
                        *i += 1;
                        continue;
                    }
                    let mut item = path.clone();
                    if t[*i] != "self" && t[*i] != "*" {
                        item.push(t[*i].clone());
                    }
                    *i += 1;
                    read_path(t, i, item, out);
                    // Skip an `as name` rename.
                    while *i < t.len() && t[*i] != "," && t[*i] != "}" {
                        *i += 1;
                    }
                }
                *i += 1;
                out.push(path);
                return;
            }
            Some("*") => {
                *i += 1;
                out.push(path);
                return;
            }
            Some(seg) if seg.chars().all(|ch| ch.is_alphanumeric() || ch == '_') => {
                if seg != "super" {
                    path.push(seg.to_string());
                } else {
                    path.pop();
                }
                *i += 1;
            }
            _ => {
                out.push(path);
                return;
            }
        }
    }
}

/// Every module path (absolute, within the crate) the file at module `module` names with a
/// `crate::` or `super::` path; inside an inline `mod x { .. }` `super` is relative to it.
pub fn references(module: &[String], text: &str) -> Vec<Vec<String>> {
    let t = tokens(&code_only(text));
    let mut out = Vec::new();
    // Inline modules open at the brace depth they were opened at.
    let mut inline: Vec<(String, usize)> = Vec::new();
    let mut depth = 0usize;
    let mut i = 0;
    while i < t.len() {
        match t[i].as_str() {
            "{" => depth += 1,
            "}" => {
                depth = depth.saturating_sub(1);
                if inline.last().is_some_and(|(_, d)| *d == depth) {
                    inline.pop();
                }
            }
            "mod" if t.get(i + 2).map(String::as_str) == Some("{") => {
                inline.push((t[i + 1].clone(), depth));
            }
            "crate" | "super" if t.get(i + 1).map(String::as_str) == Some("::") => {
                let mut here: Vec<String> = module.to_vec();
                here.extend(inline.iter().map(|(m, _)| m.clone()));
                let prefix = if t[i] == "crate" {
                    Vec::new()
                } else {
                    here.pop();
                    here
                };
                i += 1;
                read_path(&t, &mut i, prefix, &mut out);
                continue;
            }
            _ => {}
        }
        i += 1;
    }
    out
}

/// The import edges between `files` (indices), a path resolved to the file of the deepest
/// module it names; edges of a file to itself are left out.
pub fn edges(files: &[SourceFile]) -> BTreeSet<(usize, usize)> {
    let by_module: BTreeMap<&[String], usize> = files
        .iter()
        .enumerate()
        .map(|(k, f)| (f.module.as_slice(), k))
        .collect();
    let mut out = BTreeSet::new();
    for (from, f) in files.iter().enumerate() {
        for path in references(&f.module, &f.text) {
            let target = (0..=path.len())
                .rev()
                .find_map(|n| by_module.get(&path[..n]).copied());
            if let Some(to) = target.filter(|to| *to != from) {
                out.insert((from, to));
            }
        }
    }
    out
}

/// The import circles among `n` files with `edges`: each a closed walk `a -> b -> .. -> a`
/// through one strongly connected group of two or more files, first file smallest.
pub fn circles(n: usize, edges: &BTreeSet<(usize, usize)>) -> Vec<Vec<usize>> {
    let next = |a: usize| edges.range((a, 0)..(a + 1, 0)).map(|&(_, b)| b);
    let reach = |from: usize| {
        let mut seen = BTreeSet::from([from]);
        let mut todo = vec![from];
        while let Some(a) = todo.pop() {
            for b in next(a) {
                if seen.insert(b) {
                    todo.push(b);
                }
            }
        }
        seen
    };
    let reachable: Vec<BTreeSet<usize>> = (0..n).map(reach).collect();
    let mut done = BTreeSet::new();
    let mut out = Vec::new();
    for a in 0..n {
        if done.contains(&a) {
            continue;
        }
        // The files on a circle with `a`: reached from it and reaching it.
        let group: BTreeSet<usize> = reachable[a]
            .iter()
            .copied()
            .filter(|b| reachable[*b].contains(&a))
            .collect();
        done.extend(group.iter().copied());
        if group.len() < 2 {
            continue;
        }
        out.push(walk_back(a, &group, edges));
    }
    out
}

/// A shortest closed walk from `a` back to `a` inside `group` (breadth first).
fn walk_back(a: usize, group: &BTreeSet<usize>, edges: &BTreeSet<(usize, usize)>) -> Vec<usize> {
    let mut came_from: BTreeMap<usize, usize> = BTreeMap::new();
    let mut queue = std::collections::VecDeque::from([a]);
    while let Some(x) = queue.pop_front() {
        for &(_, y) in edges.range((x, 0)..(x + 1, 0)) {
            if y == a {
                // a -> .. -> x, then back to a.
                let mut walk = vec![x];
                let mut at = x;
                while let Some(&p) = came_from.get(&at) {
                    walk.push(p);
                    at = p;
                }
                walk.reverse();
                walk.push(a);
                return walk;
            }
            if group.contains(&y) && !came_from.contains_key(&y) {
                came_from.insert(y, x);
                queue.push_back(y);
            }
        }
    }
    vec![a]
}

/// The `.rs` files below `src` (sorted), as [`SourceFile`]s named from `root`.
fn read_sources(root: &Path, src: &Path) -> Result<Vec<SourceFile>, String> {
    let mut paths = Vec::new();
    let mut dirs = vec![src.to_path_buf()];
    while let Some(dir) = dirs.pop() {
        let entries =
            std::fs::read_dir(&dir).map_err(|e| format!("cannot read {}: {e}", dir.display()))?;
        for entry in entries {
            let path: PathBuf = entry
                .map_err(|e| format!("cannot read {}: {e}", dir.display()))?
                .path();
            if path.is_dir() {
                dirs.push(path);
            } else if path.extension().is_some_and(|x| x == "rs") {
                paths.push(path);
            }
        }
    }
    paths.sort();
    paths
        .into_iter()
        .map(|path| {
            let text = std::fs::read_to_string(&path)
                .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
            let rel = path.strip_prefix(src).unwrap_or(&path);
            Ok(SourceFile {
                name: path
                    .strip_prefix(root)
                    .unwrap_or(&path)
                    .display()
                    .to_string(),
                module: module_of(rel),
                text,
            })
        })
        .collect()
}

/// Fails when the files of a crate (every `crates/*/src` and `bridge/src`) import each
/// other in a circle; the message names each circle's files.
pub fn check_import_circles(root: &Path) -> Result<(), String> {
    let mut crates: Vec<(String, PathBuf)> = vec![("bridge".into(), root.join("bridge/src"))];
    let dir = root.join("crates");
    let entries =
        std::fs::read_dir(&dir).map_err(|e| format!("cannot read {}: {e}", dir.display()))?;
    for entry in entries.flatten() {
        let src = entry.path().join("src");
        if src.is_dir() {
            crates.push((entry.file_name().to_string_lossy().into_owned(), src));
        }
    }
    crates.sort();
    let mut problems = Vec::new();
    for (name, src) in &crates {
        if let Some((_, why)) = EXEMPT.iter().find(|(n, _)| n == name) {
            println!("[xtask] {name}: not checked for import circles yet ({why})");
            continue;
        }
        let files = read_sources(root, src)?;
        for circle in circles(files.len(), &edges(&files)) {
            let names: Vec<&str> = circle.iter().map(|k| files[*k].name.as_str()).collect();
            problems.push(format!("{name}: {}", names.join(" -> ")));
        }
    }
    if problems.is_empty() {
        println!(
            "[xtask] no import circle between the files of a crate ({} crates)",
            crates.len() - EXEMPT.len()
        );
        return Ok(());
    }
    Err(format!(
        "files that import each other in a circle (move the types they share down into a \
         file of their own that imports neither):\n  {}",
        problems.join("\n  ")
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(name: &str, module: &str, text: &str) -> SourceFile {
        SourceFile {
            name: name.into(),
            module: module
                .split("::")
                .filter(|s| !s.is_empty())
                .map(String::from)
                .collect(),
            text: text.into(),
        }
    }

    fn names(files: &[SourceFile]) -> Vec<Vec<String>> {
        circles(files.len(), &edges(files))
            .into_iter()
            .map(|c| c.iter().map(|k| files[*k].name.clone()).collect())
            .collect()
    }

    #[test]
    fn module_paths_follow_the_file_layout() {
        assert!(module_of(Path::new("lib.rs")).is_empty());
        assert!(module_of(Path::new("main.rs")).is_empty());
        assert_eq!(module_of(Path::new("machine.rs")), ["machine"]);
        assert_eq!(module_of(Path::new("app/mod.rs")), ["app"]);
        assert_eq!(
            module_of(Path::new("machine/stages.rs")),
            ["machine", "stages"]
        );
    }

    #[test]
    fn the_circle_of_three_sibling_files_is_found_and_named_in_order() {
        let files = [
            file("m.rs", "m", "mod a; mod b; mod c; use a::A; pub struct M;"),
            file("a.rs", "m::a", "use super::b::{B, helper};\nuse super::M;"),
            file("b.rs", "m::b", "use super::c::C;"),
            file("c.rs", "m::c", "fn f() { super::b::helper(); }"),
        ];
        assert_eq!(names(&files), [["b.rs", "c.rs", "b.rs"]]);
    }

    #[test]
    fn a_child_using_its_parent_and_the_parent_using_the_child_is_no_circle() {
        let files = [
            file("lib.rs", "", "mod machine; pub use machine::Procedure;"),
            file(
                "machine.rs",
                "machine",
                "mod state; use state::Goal; use crate::Failure;",
            ),
            file(
                "state.rs",
                "machine::state",
                "use super::{Meas, frame_from};",
            ),
        ];
        assert!(names(&files).is_empty());
        // Named through `crate::`, the parent's use of its child is an import like any other.
        let files = [
            file("machine.rs", "machine", "use crate::machine::state::Goal;"),
            file("state.rs", "machine::state", "use super::Meas;"),
        ];
        assert_eq!(names(&files), [["machine.rs", "state.rs", "machine.rs"]]);
    }

    #[test]
    fn two_files_naming_each_other_through_crate_paths_and_groups_are_a_circle() {
        let files = [
            file("lib.rs", "", "pub mod krl;"),
            file(
                "parse.rs",
                "krl::parse",
                "use crate::krl::{value::{Value, Kind as K}, Error};",
            ),
            file(
                "value.rs",
                "krl::value",
                "pub fn f() -> crate::krl::parse::Parser { todo!() }",
            ),
        ];
        assert_eq!(names(&files), [["parse.rs", "value.rs", "parse.rs"]]);
    }

    #[test]
    fn comments_strings_visibility_and_inline_test_modules_are_not_imports() {
        let text = r##"
            // use super::b::B;
            /* super::b::B */
            pub(super) fn f() -> &'static str { "super::b::B" }
            const R: &str = r#"crate::b::B"#;
            const C: char = '"';
            pub(crate) struct S;
            #[cfg(test)]
            mod tests { use super::*; }
        "##;
        let files = [
            file("a.rs", "a", text),
            file("b.rs", "b", "use crate::a::S;"),
        ];
        assert_eq!(edges(&files), BTreeSet::from([(1, 0)]));
        assert!(names(&files).is_empty());
        // The same reference in code is an edge.
        let files = [
            file("a.rs", "a", "fn g() { crate::b::h() }"),
            file("b.rs", "b", "use crate::a::S;"),
        ];
        assert_eq!(names(&files), [["a.rs", "b.rs", "a.rs"]]);
    }

    #[test]
    fn super_inside_an_inline_module_resolves_from_it() {
        // `super::super::b` from `a::tests` names `b`; `super::x` names `a` itself.
        let files = [
            file(
                "a.rs",
                "a",
                "mod tests { use super::x; use super::super::b::B; }",
            ),
            file("b.rs", "b", "use crate::a::A;"),
        ];
        assert_eq!(names(&files), [["a.rs", "b.rs", "a.rs"]]);
    }

    #[test]
    fn separate_circles_are_each_reported_once() {
        let e = BTreeSet::from([(0, 1), (1, 0), (2, 3), (3, 4), (4, 2), (4, 5)]);
        assert_eq!(circles(6, &e), [vec![0, 1, 0], vec![2, 3, 4, 2]]);
        assert!(circles(3, &BTreeSet::from([(0, 1), (1, 2), (0, 2)])).is_empty());
    }
}
