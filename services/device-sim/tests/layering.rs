//! The crate's modules import each other without a circle (issue 8: `human`,
//! `ball_in_bowl` and `calibration` used to import each other in a circle, and so did
//! `interact` and `server`). Reads every non-test source file under `src/`, collects the
//! top-level modules each one names through `crate::` (comments and test modules left out)
//! and looks for a cycle; inside `server/` it checks that no child names the parent's own items.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The code of a file without comment lines and without its `#[cfg(test)] mod tests { .. }`.
fn code(text: &str) -> String {
    let body = text.split("#[cfg(test)]\nmod tests {").next().unwrap_or("");
    body.lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every `crate::name` in `code`, for lowercase names (modules, not re-exported items).
fn crate_modules(code: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for (i, _) in code.match_indices("crate::") {
        let name: String = code[i + 7..]
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        if name.starts_with(|c: char| c.is_ascii_lowercase()) {
            out.insert(name);
        }
    }
    out
}

#[test]
fn no_module_imports_circle() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &mut files);
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in &files {
        let rel = f.strip_prefix(&src).unwrap();
        if rel.file_name().is_some_and(|n| n == "tests.rs") || rel == Path::new("lib.rs") {
            continue;
        }
        let top = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy()
            .trim_end_matches(".rs")
            .to_string();
        let text = std::fs::read_to_string(f).unwrap();
        let mut used = crate_modules(&code(&text));
        used.remove(&top);
        edges.entry(top).or_default().extend(used);
    }
    assert!(
        edges.contains_key("human") && edges.contains_key("server"),
        "{edges:?}"
    );
    // Depth-first search for a path back to where it started.
    fn cycle(
        edges: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        let last = path.last()?.clone();
        for next in edges.get(&last).into_iter().flatten() {
            if let Some(i) = path.iter().position(|p| p == next) {
                let mut c = path[i..].to_vec();
                c.push(next.clone());
                return Some(c);
            }
            path.push(next.clone());
            if let Some(c) = cycle(edges, path) {
                return Some(c);
            }
            path.pop();
        }
        None
    }
    for start in edges.keys() {
        let found = cycle(&edges, &mut vec![start.clone()]);
        assert_eq!(found, None, "import circle; the graph: {edges:#?}");
    }
    // The engines and the operator model know nothing of the trial loop or the gRPC face.
    for low in [
        "human",
        "ball_in_bowl",
        "calibration",
        "workspace",
        "domain",
    ] {
        for high in ["trial", "server", "cli"] {
            assert!(!edges[low].contains(high), "{low} imports {high}");
        }
    }
    // Inside `server/`, the children use each other, never the parent module's own items.
    for child in ["interact.rs", "convert.rs", "stream.rs"] {
        let text = std::fs::read_to_string(src.join("server").join(child)).unwrap();
        let code = code(&text);
        for (i, _) in code.match_indices("crate::server::") {
            let next: String = code[i + 15..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            assert!(
                ["convert", "stream", "interact"].contains(&next.as_str()),
                "server/{child} uses crate::server::{next}"
            );
        }
        assert!(
            !code.contains("use super::"),
            "server/{child} uses its parent"
        );
    }
}
