//! The repository's own rules, checked on its files:
//!
//! * self-contained: no code, test, script or doc names a path outside the repository;
//! * words about the code only: no issue numbers or helper letters in code and docs;
//! * host-sim by role: clap only under `host-sim/src/cli/`, and the `use crate::...` graph of
//!   host-sim has no circles, neither between files nor between its top-level modules.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// Text files of the repository (code, docs, scripts, manifests), skipping build outputs,
/// fuzz corpora and binary data.
fn text_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        let name = e.file_name().to_string_lossy().to_string();
        if p.is_dir() {
            if matches!(
                name.as_str(),
                "target" | ".git" | "corpus" | "regressions" | "artifacts" | "out" | "coverage"
            ) {
                continue;
            }
            text_files(&p, out);
        } else if matches!(
            p.extension().and_then(|x| x.to_str()),
            Some("rs" | "md" | "toml" | "sh" | "py" | "json" | "x" | "yaml" | "txt")
        ) || name == "run"
        {
            out.push(p);
        }
    }
}

fn all_text_files() -> Vec<(PathBuf, String)> {
    let mut files = Vec::new();
    text_files(&repo(), &mut files);
    files.sort();
    files
        .into_iter()
        .filter_map(|p| std::fs::read_to_string(&p).ok().map(|s| (p, s)))
        .collect()
}

fn rel(p: &Path) -> String {
    p.strip_prefix(repo()).unwrap_or(p).display().to_string()
}

#[test]
fn nothing_reads_or_cites_outside_the_repository() {
    // Built from parts, so this file does not cite what it looks for.
    let outside = [
        ["..", "shared"].join("/"),
        ["shared", "reference"].join("/"),
    ];
    let this = file!().replace('\\', "/");
    let mut bad = Vec::new();
    for (p, text) in all_text_files() {
        if rel(&p).ends_with(this.trim_start_matches("tests/")) {
            continue;
        }
        for (i, line) in text.lines().enumerate() {
            if outside.iter().any(|o| line.contains(o.as_str())) {
                bad.push(format!("{}:{}: {}", rel(&p), i + 1, line.trim()));
            }
        }
    }
    assert!(
        bad.is_empty(),
        "paths outside the repository:\n{}",
        bad.join("\n")
    );
}

/// `word` followed (after one space) by a digit, or by one capital letter standing alone.
fn names_the_process(line: &str) -> bool {
    let lower = line.to_lowercase();
    let bytes = line.as_bytes();
    for (word, capital) in [("issue ", false), ("helper ", true)] {
        let mut from = 0;
        while let Some(k) = lower[from..].find(word) {
            let at = from + k + word.len();
            let next = bytes.get(at).copied();
            let after = bytes.get(at + 1).copied();
            let hit = if capital {
                next.is_some_and(|c| c.is_ascii_uppercase())
                    && !after.is_some_and(|c| c.is_ascii_alphanumeric())
            } else {
                next.is_some_and(|c| c.is_ascii_digit())
            };
            if hit {
                return true;
            }
            from = at;
        }
    }
    false
}

#[test]
fn code_and_docs_name_no_issue_numbers_or_helpers() {
    let (issue, helper) = (format!("see {} 5", "issue"), format!("({} C)", "helper"));
    assert!(names_the_process(&issue) && names_the_process(&helper));
    assert!(!names_the_process("a helper function") && !names_the_process("the issue is"));
    let this = file!().replace('\\', "/");
    let mut bad = Vec::new();
    for (p, text) in all_text_files() {
        if rel(&p).ends_with(this.trim_start_matches("tests/")) {
            continue;
        }
        for (i, line) in text.lines().enumerate() {
            if names_the_process(line) {
                bad.push(format!("{}:{}: {}", rel(&p), i + 1, line.trim()));
            }
        }
    }
    assert!(
        bad.is_empty(),
        "history belongs in git:\n{}",
        bad.join("\n")
    );
}

/// host-sim's modules as paths (`sim::suite`, `cli`, ...) with their source text.
fn host_modules() -> BTreeMap<String, String> {
    let src = repo().join("host-sim/src");
    let mut files = Vec::new();
    text_files(&src, &mut files);
    files
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "rs"))
        .filter_map(|p| {
            let r = p.strip_prefix(&src).ok()?.with_extension("");
            let mut parts: Vec<String> =
                r.iter().map(|c| c.to_string_lossy().to_string()).collect();
            if parts.last().is_some_and(|l| l == "mod") {
                parts.pop();
            }
            let name = parts.join("::");
            if name == "main" || name == "lib" {
                return None;
            }
            Some((name, std::fs::read_to_string(&p).ok()?))
        })
        .collect()
}

/// The modules `text` names through `crate::a::b...` paths, resolved to the longest known
/// module prefix.
fn uses(text: &str, modules: &BTreeMap<String, String>) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for (k, _) in text.match_indices("crate::") {
        let rest = &text[k + "crate::".len()..];
        let path: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_' || *c == ':')
            .collect();
        let segs: Vec<&str> = path.split("::").filter(|s| !s.is_empty()).collect();
        for n in (1..=segs.len()).rev() {
            let cand = segs[..n].join("::");
            if modules.contains_key(&cand) {
                out.insert(cand);
                break;
            }
        }
    }
    out
}

/// A circle in `graph`, if there is one.
fn find_circle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        n: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(n.to_string(), 1);
        stack.push(n.to_string());
        for m in graph.get(n).into_iter().flatten() {
            match state.get(m.as_str()).copied().unwrap_or(0) {
                1 => {
                    let at = stack.iter().position(|s| s == m).unwrap_or(0);
                    let mut c = stack[at..].to_vec();
                    c.push(m.clone());
                    return Some(c);
                }
                0 => {
                    if let Some(c) = visit(m, graph, state, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in graph.keys() {
        if state.get(n.as_str()).copied().unwrap_or(0) == 0 {
            if let Some(c) = visit(n, graph, &mut state, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

#[test]
fn host_sim_imports_have_no_circles() {
    let modules = host_modules();
    assert!(modules.len() > 40, "{} modules found", modules.len());
    let mut files: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut roles: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let top = |m: &str| m.split("::").next().unwrap_or(m).to_string();
    for (name, text) in &modules {
        // Test modules may reach anywhere; the circle rule is about the code that ships.
        let code = text.split("#[cfg(test)]").next().unwrap_or(text);
        for used in uses(code, &modules) {
            // A parent naming its child (`pub mod`, re-exports) is the tree, not an import.
            if used != *name && !used.starts_with(&format!("{name}::")) {
                files.entry(name.clone()).or_default().insert(used.clone());
            }
            if top(&used) != top(name) {
                roles.entry(top(name)).or_default().insert(top(&used));
            }
        }
    }
    let mut cyc = BTreeMap::new();
    cyc.insert("a".to_string(), BTreeSet::from(["b".to_string()]));
    cyc.insert("b".to_string(), BTreeSet::from(["a".to_string()]));
    assert!(
        find_circle(&cyc).is_some(),
        "the circle finder finds circles"
    );
    assert_eq!(find_circle(&files), None, "modules importing each other");
    assert_eq!(
        find_circle(&roles),
        None,
        "top-level modules importing each other: {roles:?}"
    );
}

#[test]
fn clap_lives_in_cli_only() {
    let mut bad = Vec::new();
    for (name, text) in host_modules() {
        if name == "cli" || name.starts_with("cli::") {
            continue;
        }
        if text.contains("clap::") || text.contains("use clap") {
            bad.push(name);
        }
    }
    assert!(bad.is_empty(), "clap outside host-sim/src/cli: {bad:?}");
}
