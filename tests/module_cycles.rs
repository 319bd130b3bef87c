//! One direction of dependency (issue 36 §2): no cycle between the top-level
//! modules of `src/`, and none between the files of one module directory.
//!
//! The test reads every `src/**/*.rs` (not `src/main.rs`, which is the binary's
//! own crate root and reaches the library as `crossnorm::…`), strips comments,
//! string and char literals, and collects every path that starts with `crate::`,
//! `super::`, `self::` or the name of a child module the file declares
//! (`mod rate;` … `rate::Rule`), use trees (`use crate::{a, b::{c, d}}`) included;
//! `super` is resolved relative to the file (and to any inline `mod x { … }`).
//! A path is resolved to the file that defines it: module by module, following
//! `pub use` re-exports, so `crate::linear::Problem` counts as a use of
//! `linear/problem.rs`, not of `linear/mod.rs`.
//!
//! Items behind `#[cfg(test)]` (the unit-test modules) are skipped: a unit test
//! may reach anywhere in the crate.
//!
//! Two graphs are checked:
//! * between top-level modules (`cli`, `linear`, `nn`, `rl`, …): an edge a → b
//!   when a file under a uses a path that resolves to a file under b;
//! * for each module directory (`src/rl/`, `src/linear/solve/`, …), between its
//!   child modules (a file, or a subdirectory taken as one). The directory's own
//!   `mod.rs` is the parent, not a sibling, and is left out of that graph: it
//!   declares and dispatches to its children, and they may use what it defines.
//!
//! A `pub use` line counts as a use of what it re-exports.
//!
//! `cargo test --test module_cycles -- --ignored --nocapture` prints the graphs
//! (docs/architecture.md draws the top-level one).
//!
//! `cli` is the top: nothing else may use `crate::cli`.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, PartialEq)]
enum Tok {
    Ident(String),
    Punct(&'static str),
    Other(char),
}

fn is_ident_start(c: char) -> bool {
    c == '_' || c.is_alphabetic()
}

fn is_ident_char(c: char) -> bool {
    c == '_' || c.is_alphanumeric()
}

/// Tokens of a Rust source, comments and literals dropped.
fn tokenize(src: &str) -> Vec<Tok> {
    let c: Vec<char> = src.chars().collect();
    let n = c.len();
    let mut out = Vec::new();
    let mut i = 0;
    // Skips a (raw) string starting at c[i] == 'r' or '"'; returns the index after it.
    let skip_string = |mut i: usize| -> usize {
        if c[i] == 'r' {
            i += 1;
            let mut hashes = 0;
            while i < n && c[i] == '#' {
                hashes += 1;
                i += 1;
            }
            i += 1; // opening quote
            while i < n {
                if c[i] == '"' && (0..hashes).all(|k| i + 1 + k < n && c[i + 1 + k] == '#') {
                    return i + 1 + hashes;
                }
                i += 1;
            }
            n
        } else {
            i += 1;
            while i < n {
                match c[i] {
                    '\\' => i += 2,
                    '"' => return i + 1,
                    _ => i += 1,
                }
            }
            n
        }
    };
    // Skips a char literal or a lifetime starting at c[i] == '\''.
    let skip_quote = |i: usize| -> usize {
        if i + 1 < n && c[i + 1] == '\\' {
            let mut j = i + 2;
            while j < n && c[j] != '\'' {
                j += 1;
            }
            j + 1
        } else if i + 2 < n && c[i + 2] == '\'' {
            i + 3
        } else {
            i + 1 // a lifetime: the name follows as an identifier
        }
    };
    while i < n {
        let ch = c[i];
        if ch.is_whitespace() {
            i += 1;
        } else if ch == '/' && i + 1 < n && c[i + 1] == '/' {
            while i < n && c[i] != '\n' {
                i += 1;
            }
        } else if ch == '/' && i + 1 < n && c[i + 1] == '*' {
            let mut depth = 0;
            while i < n {
                if c[i] == '/' && i + 1 < n && c[i + 1] == '*' {
                    depth += 1;
                    i += 2;
                } else if c[i] == '*' && i + 1 < n && c[i + 1] == '/' {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if ch == '"' {
            i = skip_string(i);
        } else if ch == '\'' {
            i = skip_quote(i);
        } else if is_ident_start(ch) || ch.is_ascii_digit() {
            let start = i;
            while i < n && is_ident_char(c[i]) {
                i += 1;
            }
            let word: String = c[start..i].iter().collect();
            let raw_prefix = word == "r" || word == "br";
            if raw_prefix
                && i < n
                && (c[i] == '"'
                    || (c[i] == '#' && i + 1 < n && (c[i + 1] == '"' || c[i + 1] == '#')))
            {
                i = skip_string(i - 1);
            } else if word == "b" && i < n && c[i] == '"' {
                i = skip_string(i);
            } else if word == "b" && i < n && c[i] == '\'' {
                i = skip_quote(i);
            } else if word == "r" && i + 1 < n && c[i] == '#' && is_ident_start(c[i + 1]) {
                i += 1; // raw identifier: the name follows
            } else {
                out.push(Tok::Ident(word));
            }
        } else if ch == ':' && i + 1 < n && c[i + 1] == ':' {
            out.push(Tok::Punct("::"));
            i += 2;
        } else {
            out.push(match ch {
                '{' => Tok::Punct("{"),
                '}' => Tok::Punct("}"),
                '(' => Tok::Punct("("),
                ')' => Tok::Punct(")"),
                '[' => Tok::Punct("["),
                ']' => Tok::Punct("]"),
                ';' => Tok::Punct(";"),
                ',' => Tok::Punct(","),
                '#' => Tok::Punct("#"),
                '*' => Tok::Punct("*"),
                other => Tok::Other(other),
            });
            i += 1;
        }
    }
    out
}

fn is_p(t: Option<&Tok>, p: &str) -> bool {
    matches!(t, Some(Tok::Punct(q)) if *q == p)
}

fn is_id(t: Option<&Tok>, s: &str) -> bool {
    matches!(t, Some(Tok::Ident(w)) if w == s)
}

/// The index after the bracketed group opening at `toks[i]`.
fn skip_group(toks: &[Tok], i: usize) -> usize {
    let mut depth = 0i32;
    let mut j = i;
    while j < toks.len() {
        match &toks[j] {
            Tok::Punct("{") | Tok::Punct("(") | Tok::Punct("[") => depth += 1,
            Tok::Punct("}") | Tok::Punct(")") | Tok::Punct("]") => {
                depth -= 1;
                if depth == 0 {
                    return j + 1;
                }
            }
            _ => {}
        }
        j += 1;
    }
    j
}

/// Drops every item that follows `#[cfg(test)]`.
fn drop_cfg_test(toks: Vec<Tok>) -> Vec<Tok> {
    let mut out = Vec::with_capacity(toks.len());
    let mut i = 0;
    while i < toks.len() {
        let cfg_test = is_p(toks.get(i), "#")
            && is_p(toks.get(i + 1), "[")
            && is_id(toks.get(i + 2), "cfg")
            && is_p(toks.get(i + 3), "(")
            && is_id(toks.get(i + 4), "test")
            && is_p(toks.get(i + 5), ")")
            && is_p(toks.get(i + 6), "]");
        if !cfg_test {
            out.push(toks[i].clone());
            i += 1;
            continue;
        }
        i += 7;
        // Further attributes, then the item: up to a `;` or a closed `{ … }` at depth 0.
        while is_p(toks.get(i), "#") && is_p(toks.get(i + 1), "[") {
            i = skip_group(&toks, i + 1);
        }
        while i < toks.len() {
            match &toks[i] {
                Tok::Punct(";") => {
                    i += 1;
                    break;
                }
                Tok::Punct("{") => {
                    i = skip_group(&toks, i);
                    break;
                }
                Tok::Punct("(") | Tok::Punct("[") => i = skip_group(&toks, i),
                _ => i += 1,
            }
        }
    }
    out
}

/// One source file: its module path and what it declares, re-exports and uses.
#[derive(Debug, Default)]
struct SrcFile {
    rel: String,
    module: Vec<String>,
    /// `pub use` names: exported name → absolute target path; `*` for globs.
    reexports: Vec<(String, Vec<String>)>,
    /// Absolute paths used outside `mod` and `pub use` lines.
    uses: Vec<Vec<String>>,
    /// Absolute paths named by `pub use` lines.
    reexport_uses: Vec<Vec<String>>,
}

/// Leaves of a use tree starting at `toks[i]`, relative to `prefix`; returns
/// (leaf path, exported name) pairs and the index after the tree.
fn use_tree(
    toks: &[Tok],
    mut i: usize,
    prefix: Vec<String>,
    out: &mut Vec<(Vec<String>, String)>,
) -> usize {
    let mut path = prefix;
    loop {
        match toks.get(i) {
            Some(Tok::Ident(w)) => {
                path.push(w.clone());
                i += 1;
                if is_p(toks.get(i), "::") {
                    i += 1;
                    continue;
                }
                let mut name = w.clone();
                if is_id(toks.get(i), "as") {
                    if let Some(Tok::Ident(alias)) = toks.get(i + 1) {
                        name = alias.clone();
                    }
                    i += 2;
                }
                if name == "self" {
                    path.pop();
                    name = path.last().cloned().unwrap_or_default();
                }
                out.push((path, name));
                return i;
            }
            Some(Tok::Punct("*")) => {
                out.push((path, "*".to_string()));
                return i + 1;
            }
            Some(Tok::Punct("{")) => {
                i += 1;
                while i < toks.len() && !is_p(toks.get(i), "}") {
                    i = use_tree(toks, i, path.clone(), out);
                    if is_p(toks.get(i), ",") {
                        i += 1;
                    }
                }
                return i + 1;
            }
            _ => return i,
        }
    }
}

/// Makes `path` (relative, in module `scope` of a file declaring `children`)
/// absolute; None when it is not a path into this crate.
fn absolute(path: &[String], scope: &[String], children: &BTreeSet<String>) -> Option<Vec<String>> {
    let first = path.first()?;
    let (mut base, rest) = match first.as_str() {
        "crate" => (Vec::new(), &path[1..]),
        "self" => (scope.to_vec(), &path[1..]),
        "super" => (scope.to_vec(), path),
        w if children.contains(w) => (scope.to_vec(), path),
        _ => return None,
    };
    let mut rest = rest;
    while let Some(s) = rest.first() {
        if s == "super" {
            base.pop()?;
            rest = &rest[1..];
        } else if s == "self" {
            rest = &rest[1..];
        } else {
            break;
        }
    }
    base.extend(rest.iter().cloned());
    Some(base)
}

fn parse_file(rel: &str, module: Vec<String>, text: &str) -> SrcFile {
    let toks = drop_cfg_test(tokenize(text));
    let mut f = SrcFile {
        rel: rel.to_string(),
        module: module.clone(),
        ..Default::default()
    };
    // Child modules declared by `mod x;` / `mod x { … }`, per scope (file level only
    // matters in practice; inline modules get their own scope below).
    let mut children_of: BTreeMap<Vec<String>, BTreeSet<String>> = BTreeMap::new();
    {
        let mut scope = vec![(module.clone(), 0i32)];
        let mut depth = 0i32;
        for (i, t) in toks.iter().enumerate() {
            match t {
                Tok::Ident(w) if w == "mod" => {
                    if let Some(Tok::Ident(name)) = toks.get(i + 1) {
                        let cur = scope.last().unwrap().0.clone();
                        children_of
                            .entry(cur.clone())
                            .or_default()
                            .insert(name.clone());
                        if is_p(toks.get(i + 2), "{") {
                            let mut inner = cur;
                            inner.push(name.clone());
                            scope.push((inner, depth + 1));
                        }
                    }
                }
                Tok::Punct("{") => depth += 1,
                Tok::Punct("}") => {
                    if scope.last().unwrap().1 == depth && scope.len() > 1 {
                        scope.pop();
                    }
                    depth -= 1;
                }
                _ => {}
            }
        }
    }
    let empty = BTreeSet::new();
    let mut scope = vec![(module.clone(), 0i32)];
    let mut depth = 0i32;
    let mut i = 0;
    while i < toks.len() {
        let cur = scope.last().unwrap().0.clone();
        let children = children_of.get(&cur).unwrap_or(&empty);
        match &toks[i] {
            Tok::Punct("{") => {
                depth += 1;
                i += 1;
            }
            Tok::Punct("}") => {
                if scope.last().unwrap().1 == depth && scope.len() > 1 {
                    scope.pop();
                }
                depth -= 1;
                i += 1;
            }
            Tok::Ident(w) if w == "mod" => {
                if let Some(Tok::Ident(name)) = toks.get(i + 1) {
                    if is_p(toks.get(i + 2), "{") {
                        let mut inner = cur.clone();
                        inner.push(name.clone());
                        depth += 1;
                        scope.push((inner, depth));
                        i += 3;
                        continue;
                    }
                }
                i += 2;
            }
            Tok::Ident(w) if w == "use" => {
                // `pub use` / `pub(crate) use` re-export or a plain `use`.
                let public = is_id(toks.get(i.wrapping_sub(1)), "pub")
                    || (is_p(toks.get(i.wrapping_sub(1)), ")")
                        && (2..=4).any(|k| i >= k && is_id(toks.get(i - k), "pub")));
                let mut leaves = Vec::new();
                let start = if is_p(toks.get(i + 1), "::") {
                    i + 2
                } else {
                    i + 1
                };
                let end = use_tree(&toks, start, Vec::new(), &mut leaves);
                for (path, name) in leaves {
                    if let Some(abs) = absolute(&path, &cur, children) {
                        if public && cur == module {
                            f.reexports.push((name, abs.clone()));
                            f.reexport_uses.push(abs);
                        } else {
                            f.uses.push(abs);
                        }
                    }
                }
                i = end.max(i + 1);
            }
            Tok::Ident(_)
                if !is_p(toks.get(i.wrapping_sub(1)), "::") && is_p(toks.get(i + 1), "::") =>
            {
                // An expression or type path: idents joined by `::` (a trailing
                // `::<…>` or `::{…}` ends it).
                let mut path = Vec::new();
                let mut j = i;
                while let Some(Tok::Ident(s)) = toks.get(j) {
                    path.push(s.clone());
                    if is_p(toks.get(j + 1), "::") && matches!(toks.get(j + 2), Some(Tok::Ident(_)))
                    {
                        j += 2;
                    } else {
                        j += 1;
                        break;
                    }
                }
                if let Some(abs) = absolute(&path, &cur, children) {
                    f.uses.push(abs);
                }
                i = j.max(i + 1);
            }
            _ => i += 1,
        }
    }
    f
}

/// Module path of a file under src/: `rl/agent.rs` → [rl, agent]; `rl/mod.rs` → [rl].
fn module_of(rel: &Path) -> Vec<String> {
    let mut m: Vec<String> = rel
        .parent()
        .into_iter()
        .flat_map(|p| p.components())
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    let stem = rel.file_stem().unwrap().to_string_lossy().into_owned();
    if stem != "mod" && stem != "lib" {
        m.push(stem);
    }
    m
}

fn rs_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rs_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

struct Crate {
    files: Vec<SrcFile>,
    by_module: BTreeMap<Vec<String>, usize>,
}

impl Crate {
    fn load(src: &Path) -> Crate {
        let mut paths = Vec::new();
        rs_files(src, &mut paths);
        let mut files = Vec::new();
        for p in paths {
            let rel = p.strip_prefix(src).unwrap();
            if rel == Path::new("main.rs") {
                continue;
            }
            let text = fs::read_to_string(&p).unwrap();
            files.push(parse_file(&rel.to_string_lossy(), module_of(rel), &text));
        }
        let by_module = files
            .iter()
            .enumerate()
            .map(|(i, f)| (f.module.clone(), i))
            .collect();
        Crate { files, by_module }
    }

    /// The file that defines the item at absolute `path`.
    fn resolve(&self, path: &[String], hops: usize) -> usize {
        let mut cur = self.by_module[&Vec::new()];
        let mut k = 0;
        while k < path.len() {
            let mut next = path[..=k].to_vec();
            if let Some(&child) = self.by_module.get(&next) {
                cur = child;
                k += 1;
                continue;
            }
            if hops < 8 {
                let f = &self.files[cur];
                if let Some((_, target)) = f.reexports.iter().find(|(name, _)| *name == path[k]) {
                    next = target.clone();
                    next.extend(path[k + 1..].iter().cloned());
                    return self.resolve(&next, hops + 1);
                }
                for (name, target) in &f.reexports {
                    if name == "*" {
                        let mut via = target.clone();
                        via.extend(path[k..].iter().cloned());
                        let r = self.resolve(&via, hops + 1);
                        if self.files[r].module.len() > target.len() {
                            return r;
                        }
                    }
                }
            }
            break;
        }
        cur
    }

    /// Edges file → file, without self-edges; the flag marks an edge that only a
    /// `pub use` line makes.
    fn file_edges(&self) -> Vec<(usize, usize, bool)> {
        let mut edges = BTreeSet::new();
        for (i, f) in self.files.iter().enumerate() {
            let plain = f.uses.iter().map(|p| (p, false));
            for (p, facade) in plain.chain(f.reexport_uses.iter().map(|p| (p, true))) {
                let j = self.resolve(p, 0);
                if j != i {
                    edges.insert((i, j, facade));
                }
            }
        }
        let plain: BTreeSet<_> = edges.iter().filter(|e| !e.2).map(|e| (e.0, e.1)).collect();
        edges
            .into_iter()
            .filter(|e| !e.2 || !plain.contains(&(e.0, e.1)))
            .collect()
    }
}

type Graph = BTreeMap<String, BTreeSet<String>>;

/// For each edge a → b, the file pairs that make it.
type Why = BTreeMap<(String, String), BTreeSet<String>>;

/// The first cycle found (a → … → a), if any.
fn find_cycle(g: &Graph) -> Option<Vec<String>> {
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        New,
        Open,
        Done,
    }
    fn visit(
        g: &Graph,
        v: &str,
        mark: &mut BTreeMap<String, Mark>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        mark.insert(v.to_string(), Mark::Open);
        stack.push(v.to_string());
        for w in g.get(v).into_iter().flatten() {
            match mark.get(w.as_str()).copied().unwrap_or(Mark::New) {
                Mark::Open => {
                    let at = stack.iter().position(|s| s == w).unwrap();
                    let mut cycle = stack[at..].to_vec();
                    cycle.push(w.clone());
                    return Some(cycle);
                }
                Mark::New => {
                    if let Some(c) = visit(g, w, mark, stack) {
                        return Some(c);
                    }
                }
                Mark::Done => {}
            }
        }
        stack.pop();
        mark.insert(v.to_string(), Mark::Done);
        None
    }
    let mut mark = BTreeMap::new();
    for v in g.keys() {
        if mark.get(v.as_str()).copied().unwrap_or(Mark::New) == Mark::New {
            let mut stack = Vec::new();
            if let Some(c) = visit(g, v, &mut mark, &mut stack) {
                return Some(c);
            }
        }
    }
    None
}

/// Every cycle, one per strongly connected group (so one failure names them all).
fn all_cycles(g: &Graph) -> Vec<Vec<String>> {
    let mut g = g.clone();
    let mut out = Vec::new();
    while let Some(c) = find_cycle(&g) {
        // Break the cycle's last edge and look again.
        let (a, b) = (&c[c.len() - 2], &c[c.len() - 1]);
        g.get_mut(a).unwrap().remove(b);
        out.push(c);
    }
    out
}

fn add_edge(g: &mut Graph, a: &str, b: &str, why: &mut Why, how: String) {
    g.entry(a.to_string()).or_default().insert(b.to_string());
    g.entry(b.to_string()).or_default();
    why.entry((a.to_string(), b.to_string()))
        .or_default()
        .insert(how);
}

fn describe(cycle: &[String], why: &Why) -> String {
    let mut s = cycle.join(" → ");
    for w in cycle.windows(2) {
        let files: Vec<_> = why[&(w[0].clone(), w[1].clone())].iter().cloned().collect();
        s.push_str(&format!("\n    {} → {}: {}", w[0], w[1], files.join(", ")));
    }
    s
}

fn load() -> Crate {
    Crate::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"))
}

#[test]
fn top_level_modules_have_no_cycle() {
    let krate = load();
    let mut g = Graph::new();
    let mut why = BTreeMap::new();
    for (i, j, _) in krate.file_edges() {
        let (a, b) = (&krate.files[i], &krate.files[j]);
        let (Some(ta), Some(tb)) = (a.module.first(), b.module.first()) else {
            continue; // lib.rs, the crate root
        };
        if ta != tb {
            add_edge(
                &mut g,
                ta,
                tb,
                &mut why,
                format!("{} uses {}", a.rel, b.rel),
            );
        }
    }
    let cycles = all_cycles(&g);
    assert!(
        cycles.is_empty(),
        "cycles between top-level modules:\n{}",
        cycles
            .iter()
            .map(|c| describe(c, &why))
            .collect::<Vec<_>>()
            .join("\n")
    );
    // cli is the top.
    let users: Vec<_> = g
        .iter()
        .filter(|(a, bs)| a.as_str() != "cli" && bs.contains("cli"))
        .map(|(a, _)| a.clone())
        .collect();
    assert!(
        users.is_empty(),
        "modules below cli use crate::cli: {users:?}"
    );
}

#[test]
fn files_of_a_module_directory_have_no_cycle() {
    let krate = load();
    // Directory module → its graph between child nodes.
    let mut graphs: BTreeMap<Vec<String>, (Graph, Why)> = BTreeMap::new();
    // The directory's own mod.rs is its parent module, not a sibling: it declares
    // and dispatches to its children, and they may use what it defines.
    let node = |dir: &[String], f: &SrcFile| -> Option<String> {
        if !f.module.starts_with(dir) {
            return None;
        }
        f.module.get(dir.len()).cloned()
    };
    let dirs: BTreeSet<Vec<String>> = krate
        .files
        .iter()
        .filter(|f| !f.module.is_empty())
        .map(|f| f.module[..f.module.len() - 1].to_vec())
        .collect();
    for (i, j, _) in krate.file_edges() {
        let (a, b) = (&krate.files[i], &krate.files[j]);
        for dir in &dirs {
            if let (Some(na), Some(nb)) = (node(dir, a), node(dir, b)) {
                if na != nb {
                    let (g, why) = graphs.entry(dir.clone()).or_default();
                    add_edge(g, &na, &nb, why, format!("{} uses {}", a.rel, b.rel));
                }
            }
        }
    }
    let mut report = Vec::new();
    for (dir, (g, why)) in &graphs {
        for c in all_cycles(g) {
            report.push(format!("src/{}/: {}", dir.join("/"), describe(&c, why)));
        }
    }
    assert!(
        report.is_empty(),
        "cycles between the files of a module directory:\n{}",
        report.join("\n")
    );
}

#[test]
fn cycle_finder_finds_a_hand_made_cycle() {
    let graph = |edges: &[(&str, &str)]| {
        let mut g = Graph::new();
        for (a, b) in edges {
            g.entry(a.to_string()).or_default().insert(b.to_string());
            g.entry(b.to_string()).or_default();
        }
        g
    };
    let acyclic = graph(&[("cli", "rl"), ("rl", "nn"), ("cli", "nn"), ("nn", "simd")]);
    assert_eq!(find_cycle(&acyclic), None);
    let cyclic = graph(&[("cli", "rl"), ("rl", "nn"), ("nn", "simd"), ("simd", "rl")]);
    assert_eq!(
        find_cycle(&cyclic),
        Some(vec!["rl".into(), "nn".into(), "simd".into(), "rl".into()])
    );
    let two = graph(&[("a", "b"), ("b", "a"), ("c", "d"), ("d", "c")]);
    assert_eq!(all_cycles(&two).len(), 2);
}

#[test]
fn parser_resolves_super_use_trees_and_reexports() {
    let files = vec![
        parse_file("lib.rs", vec![], "pub mod a; pub mod b;"),
        parse_file(
            "a/mod.rs",
            vec!["a".into()],
            "mod x; pub mod y; pub use x::{Thing, Other as Renamed};\n#[cfg(test)] mod tests { use crate::b::Hidden; }",
        ),
        parse_file("a/x.rs", vec!["a".into(), "x".into()], "use super::y::{self, Why}; // crate::b::NotThis\nfn f() { let s = \"crate::b::Nope\"; crate::b::f(); }"),
        parse_file("a/y.rs", vec!["a".into(), "y".into()], "use crate::a::Renamed;"),
        parse_file("b.rs", vec!["b".into()], "use crate::{a::{self, Thing}};"),
    ];
    let by_module = files
        .iter()
        .enumerate()
        .map(|(i, f)| (f.module.clone(), i))
        .collect();
    let krate = Crate { files, by_module };
    let named = |facade: bool| -> BTreeSet<(String, String)> {
        krate
            .file_edges()
            .into_iter()
            .filter(|e| facade || !e.2)
            .map(|(i, j, _)| (krate.files[i].rel.clone(), krate.files[j].rel.clone()))
            .collect()
    };
    let e = |a: &str, b: &str| (a.to_string(), b.to_string());
    let plain = named(false);
    let expected: BTreeSet<_> = [
        e("a/x.rs", "a/y.rs"),
        e("a/x.rs", "b.rs"),
        e("a/y.rs", "a/x.rs"),
        e("b.rs", "a/mod.rs"),
        e("b.rs", "a/x.rs"),
    ]
    .into_iter()
    .collect();
    assert_eq!(plain, expected);
    let with_facade = named(true);
    assert!(with_facade.contains(&e("a/mod.rs", "a/x.rs")));
}

#[test]
#[ignore = "prints the graphs; run with --ignored --nocapture"]
fn print_graphs() {
    let krate = load();
    let mut g: BTreeMap<Vec<String>, Graph> = BTreeMap::new();
    for (i, j, _) in krate.file_edges() {
        let (a, b) = (&krate.files[i].module, &krate.files[j].module);
        // The deepest directory holding both, and the child of it each is under.
        let common = a.iter().zip(b).take_while(|(x, y)| x == y).count();
        if let (Some(na), Some(nb)) = (a.get(common), b.get(common)) {
            let dir = a[..common].to_vec();
            let e = g.entry(dir).or_default();
            e.entry(na.clone()).or_default().insert(nb.clone());
        }
    }
    for (dir, edges) in &g {
        println!(
            "src/{}",
            dir.iter().map(|d| format!("{d}/")).collect::<String>()
        );
        for (a, bs) in edges {
            println!(
                "  {a} → {}",
                bs.iter().cloned().collect::<Vec<_>>().join(", ")
            );
        }
    }
}
