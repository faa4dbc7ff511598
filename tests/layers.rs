//! The import rule, made mechanical: the non-test code of a top-level module in `src/` names
//! (`crate::X`, or `super::…::X` up to the crate root) only modules listed before it in
//! `safecast::LAYERS`, and the top-level module graph has no cycle.
//!
//! The sources are read as text: comments, string literals and `#[cfg(test)]` items are blanked
//! first, so doc links and test helpers do not count.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A reference from one file to a top-level module.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct Ref {
    target: String,
    line: usize,
}

/// `text` with comments, string and char literals replaced by spaces (newlines kept), so
/// offsets and line numbers stay those of the file.
fn code_only(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = b.to_vec();
    let blank = |out: &mut Vec<u8>, from: usize, to: usize| {
        for c in &mut out[from..to] {
            if *c != b'\n' {
                *c = b' ';
            }
        }
    };
    let mut i = 0;
    while i < b.len() {
        if b[i..].starts_with(b"//") {
            let end = b[i..]
                .iter()
                .position(|&c| c == b'\n')
                .map_or(b.len(), |p| i + p);
            blank(&mut out, i, end);
            i = end;
        } else if b[i..].starts_with(b"/*") {
            let mut depth = 0;
            let mut j = i;
            while j < b.len() {
                if b[j..].starts_with(b"/*") {
                    depth += 1;
                    j += 2;
                } else if b[j..].starts_with(b"*/") {
                    depth -= 1;
                    j += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    j += 1;
                }
            }
            blank(&mut out, i, j);
            i = j;
        } else if b[i] == b'r'
            && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'))
            && b[i + 1..].iter().take_while(|&&c| c == b'#').count() + i + 1 < b.len()
            && b[i + 1 + b[i + 1..].iter().take_while(|&&c| c == b'#').count()] == b'"'
        {
            let hashes = b[i + 1..].iter().take_while(|&&c| c == b'#').count();
            let mut close = vec![b'"'];
            close.extend(std::iter::repeat_n(b'#', hashes));
            let start = i + 2 + hashes;
            let end = b[start..]
                .windows(close.len())
                .position(|w| w == close.as_slice())
                .map_or(b.len(), |p| start + p + close.len());
            blank(&mut out, i, end);
            i = end;
        } else if b[i] == b'"' {
            let mut j = i + 1;
            while j < b.len() && b[j] != b'"' {
                j += if b[j] == b'\\' { 2 } else { 1 };
            }
            let end = (j + 1).min(b.len());
            blank(&mut out, i, end);
            i = end;
        } else if b[i] == b'\'' {
            // A char literal ('x', '\n', '\u{..}'), not a lifetime ('a).
            let end = if b.get(i + 1) == Some(&b'\\') {
                b[i + 2..]
                    .iter()
                    .position(|&c| c == b'\'')
                    .map(|p| i + 2 + p + 1)
            } else if b.get(i + 2) == Some(&b'\'') {
                Some(i + 3)
            } else {
                None
            };
            match end {
                Some(end) => {
                    blank(&mut out, i, end);
                    i = end;
                }
                None => i += 1,
            }
        } else {
            i += 1;
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Blanks every `#[cfg(test)]` item (the attribute and the item after it: up to its `;` or its
/// closing brace). Returns the code and the names of `#[cfg(test)] mod NAME;` file modules.
fn strip_test_items(code: &str) -> (String, Vec<String>) {
    let mut out = code.as_bytes().to_vec();
    let mut test_mods = Vec::new();
    let mut from = 0;
    while let Some(p) = code[from..].find("#[cfg(test)]") {
        let start = from + p;
        let b = code.as_bytes();
        let mut j = start + "#[cfg(test)]".len();
        let mut depth = 0usize;
        let end = loop {
            if j >= b.len() {
                break b.len();
            }
            match b[j] {
                b'{' => depth += 1,
                b'}' => {
                    depth = depth.saturating_sub(1);
                    if depth == 0 {
                        break j + 1;
                    }
                }
                b';' if depth == 0 => break j + 1,
                _ => {}
            }
            j += 1;
        };
        let item = &code[start..end];
        if item.trim_end().ends_with(';')
            && let Some(rest) = item.split("mod ").nth(1)
        {
            let name = rest.trim_end_matches(|c: char| c == ';' || c.is_whitespace());
            if name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                test_mods.push(name.to_string());
            }
        }
        for c in &mut out[start..end] {
            if *c != b'\n' {
                *c = b' ';
            }
        }
        from = end;
    }
    (String::from_utf8_lossy(&out).into_owned(), test_mods)
}

fn ident_at(s: &str) -> Option<&str> {
    let end = s
        .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .unwrap_or(s.len());
    (end > 0).then(|| &s[..end])
}

/// The first segments of the paths in a `{a::b, c, d::{e, f}}` group (`s` starts after `{`).
fn group_heads(s: &str) -> Vec<String> {
    let mut heads = Vec::new();
    let mut depth = 0;
    let mut at_start = true;
    for (k, c) in s.char_indices() {
        match c {
            '{' => depth += 1,
            '}' if depth == 0 => break,
            '}' => depth -= 1,
            ',' if depth == 0 => at_start = true,
            c if c.is_whitespace() => {}
            _ if at_start && depth == 0 => {
                at_start = false;
                if let Some(id) = ident_at(&s[k..]) {
                    heads.push(id.to_string());
                }
            }
            _ => {}
        }
    }
    heads
}

/// The top-level modules named by `code`, for a file whose module path is `module` (e.g.
/// `["perturb", "apply"]`), with the line of each mention.
fn references(code: &str, module: &[String]) -> BTreeSet<Ref> {
    let mut refs = BTreeSet::new();
    // The modules a path (or a `{…}` group of paths) right after `crate::` names.
    let add = |refs: &mut BTreeSet<Ref>, rest: &str, line: usize| {
        let targets = match rest.strip_prefix('{') {
            Some(group) => group_heads(group),
            None => ident_at(rest).map(str::to_string).into_iter().collect(),
        };
        for target in targets {
            refs.insert(Ref { target, line });
        }
    };
    let line_of = |pos: usize| code[..pos].matches('\n').count() + 1;
    let word_start = |pos: usize| {
        pos == 0 || {
            let c = code.as_bytes()[pos - 1];
            !(c.is_ascii_alphanumeric() || c == b'_' || c == b':' || c == b'$')
        }
    };
    for (pos, _) in code.match_indices("crate::") {
        if !word_start(pos) {
            continue;
        }
        let rest = &code[pos + "crate::".len()..];
        add(&mut refs, rest, line_of(pos));
    }
    for (pos, _) in code.match_indices("super::") {
        if !word_start(pos) {
            continue;
        }
        let mut rest = &code[pos..];
        let mut ups = 0;
        while let Some(r) = rest.strip_prefix("super::") {
            ups += 1;
            rest = r;
        }
        if ups < module.len() {
            continue; // stays inside the top-level module
        }
        add(&mut refs, rest, line_of(pos));
    }
    refs
}

/// Every `.rs` file under `dir`, sorted.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(&d)
            .unwrap_or_else(|e| panic!("reading {}: {e}", d.display()))
            .map(|e| e.expect("directory entry").path())
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The module path of a file under `src/` (`src/perturb/apply.rs` → `[perturb, apply]`).
fn module_path(src: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src).expect("file under src/");
    rel.with_extension("")
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect()
}

/// Top-level module → (module it names → first file:line naming it), over non-test code.
type Graph = BTreeMap<String, BTreeMap<String, String>>;

fn module_graph(src: &Path) -> Graph {
    let files = rust_files(src);
    let mut stripped = BTreeMap::new();
    let mut test_files: BTreeSet<PathBuf> = BTreeSet::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        let (code, test_mods) = strip_test_items(&code_only(&text));
        let dir = match f.file_name().and_then(|n| n.to_str()) {
            Some("lib.rs") | Some("main.rs") => src.to_path_buf(),
            _ => f.with_extension(""),
        };
        for m in test_mods {
            test_files.insert(dir.join(format!("{m}.rs")));
            test_files.insert(dir.join(m));
        }
        stripped.insert(f.clone(), code);
    }
    let mut graph = Graph::new();
    for (f, code) in &stripped {
        if test_files.iter().any(|t| f.starts_with(t)) {
            continue;
        }
        let module = module_path(src, f);
        if module == ["lib"] || module == ["main"] {
            continue;
        }
        let edges = graph.entry(module[0].clone()).or_default();
        for r in references(code, &module) {
            if r.target != module[0] {
                let at = format!("{}:{}", f.display(), r.line);
                edges.entry(r.target).or_insert(at);
            }
        }
    }
    graph
}

/// A cycle of the graph, if it has one.
fn find_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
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
                    let from = stack.iter().position(|s| s == m).unwrap_or(0);
                    let mut cycle = stack[from..].to_vec();
                    cycle.push(m.clone());
                    return Some(cycle);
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
        if state.get(n.as_str()).copied().unwrap_or(0) == 0
            && let Some(c) = visit(n, graph, &mut state, &mut Vec::new())
        {
            return Some(c);
        }
    }
    None
}

#[test]
fn imports_follow_the_declared_layers_and_have_no_cycle() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let layers = safecast::LAYERS;
    let rank = |m: &str| layers.iter().position(|l| *l == m);
    let graph = module_graph(&src);

    // Every top-level module has a place in the order, and every listed one exists.
    let mut top: BTreeSet<String> = BTreeSet::new();
    for entry in std::fs::read_dir(&src).expect("src/") {
        let p = entry.expect("entry").path();
        let name = p.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
        if (p.is_dir() || p.extension().is_some_and(|e| e == "rs"))
            && !matches!(name, "lib" | "main" | "properties")
        {
            top.insert(name.to_string());
        }
    }
    let unlisted: Vec<&String> = top.iter().filter(|m| rank(m).is_none()).collect();
    assert!(
        unlisted.is_empty(),
        "modules missing from safecast::LAYERS: {unlisted:?}"
    );
    let missing: Vec<&&str> = layers.iter().filter(|l| !top.contains(**l)).collect();
    assert!(
        missing.is_empty(),
        "LAYERS lists absent modules: {missing:?}"
    );

    let mut against = Vec::new();
    for (from, edges) in &graph {
        for (to, at) in edges {
            match (rank(from), rank(to)) {
                (Some(a), Some(b)) if b < a => {}
                (_, None) => against.push(format!("{at}: `{from}` names unknown `crate::{to}`")),
                _ => against.push(format!(
                    "{at}: `{from}` uses `{to}`, which comes after it in LAYERS"
                )),
            }
        }
    }
    assert!(
        against.is_empty(),
        "imports against the layer order:\n{}",
        against.join("\n")
    );

    let plain: BTreeMap<String, BTreeSet<String>> = graph
        .iter()
        .map(|(k, v)| (k.clone(), v.keys().cloned().collect()))
        .collect();
    assert_eq!(find_cycle(&plain), None, "cycle between top-level modules");
}

#[test]
fn the_checker_sees_paths_and_skips_comments_strings_and_tests() {
    let text = r#"
//! Links to [`crate::cli`] in docs do not count.
use crate::{policy::Image, dtw, record::{self, Label}};
use super::super::probe::Probe;
use super::sibling;
fn f() -> String {
    crate::rollout::run();
    let s = "crate::campaign";
    let c = '"';
    /* crate::demos */
    s.to_string()
}
#[cfg(test)]
mod tests {
    use crate::report;
}
#[cfg(test)]
mod more;
"#;
    let (code, test_mods) = strip_test_items(&code_only(text));
    assert_eq!(test_mods, vec!["more".to_string()]);
    let module = ["scene".to_string(), "build".to_string()];
    let found: BTreeSet<String> = references(&code, &module)
        .into_iter()
        .map(|r| r.target)
        .collect();
    let want: BTreeSet<String> = ["policy", "dtw", "record", "probe", "rollout"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    assert_eq!(found, want);

    let g: BTreeMap<String, BTreeSet<String>> = [
        ("a", vec!["b"]),
        ("b", vec!["c"]),
        ("c", vec!["a"]),
        ("d", vec!["a"]),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v.into_iter().map(String::from).collect()))
    .collect();
    assert_eq!(
        find_cycle(&g),
        Some(vec!["a".into(), "b".into(), "c".into(), "a".into()])
    );
    let mut acyclic = g.clone();
    acyclic.insert("c".into(), BTreeSet::new());
    assert_eq!(find_cycle(&acyclic), None);
}
