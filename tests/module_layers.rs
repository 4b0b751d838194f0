//! The modules depend downward only: every `crate::`, `super::`, `self::` and child-module path in
//! `src/**/*.rs` (and `permap::` in the command-line tool) is resolved to the file that defines what
//! it names, and the test fails when a file reaches a top-level module above its own in [`LAYERS`]
//! or when files import each other (any cycle of files). Unit-test modules (`#[cfg(test)] mod`)
//! are left out: a test may use anything. A `pub use` is a module's face, not a dependency of the
//! file that holds it: a path through it is followed to the file it re-exports.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The top-level modules from the bottom up (`lib` is the crate root, `cli` and `main` the
/// command-line tool). A file may use its own top-level module and those before it.
const LAYERS: &[&str] = &[
    "error",
    "geometry",
    "stats",
    "seeds",
    "memory",
    "vocab",
    "scene",
    "model",
    "eval",
    "planner",
    "calibrate",
    "sim",
    "testkit",
    "lib",
    "cli",
    "main",
];

type Module = Vec<String>;

/// One source file: its module path, its text without comments, strings and unit tests, the
/// child modules it declares, and whether it belongs to the binary.
struct File {
    path: PathBuf,
    text: String,
    children: BTreeSet<String>,
    binary: bool,
}

/// The module path of `rel` (relative to `src/`): `eval/cpu/mod.rs` is `eval::cpu`, `lib.rs` the
/// root, `main.rs` the module `main`.
fn module_of(rel: &Path) -> Module {
    let mut parts: Vec<String> = rel.iter().map(|p| p.to_string_lossy().into_owned()).collect();
    let last = parts.pop().unwrap();
    let stem = last.trim_end_matches(".rs").to_string();
    if !(stem == "mod" || (parts.is_empty() && stem == "lib")) {
        parts.push(stem);
    }
    parts
}

fn collect(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.is_dir() {
            collect(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// `src` with comments removed and the insides of string and character literals blanked, so that
/// neither a doc link nor a message is read as a path.
fn sanitise(src: &str) -> String {
    let b = src.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if c == b'/' && b.get(i + 1) == Some(&b'*') {
            let mut depth = 0;
            while i < b.len() {
                if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
                    depth += 1;
                    i += 2;
                } else if b[i] == b'*' && b.get(i + 1) == Some(&b'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if c == b'r' && (b.get(i + 1) == Some(&b'#') || b.get(i + 1) == Some(&b'"')) && !ident_before(b, i) {
            // A raw string r#"…"#.
            let mut j = i + 1;
            let mut hashes = 0;
            while b.get(j) == Some(&b'#') {
                hashes += 1;
                j += 1;
            }
            if b.get(j) != Some(&b'"') {
                out.push(c);
                i += 1;
                continue;
            }
            j += 1;
            loop {
                if j >= b.len() {
                    break;
                }
                if b[j] == b'"' && (0..hashes).all(|h| b.get(j + 1 + h) == Some(&b'#')) {
                    j += 1 + hashes;
                    break;
                }
                j += 1;
            }
            out.extend_from_slice(b"\"\"");
            i = j;
        } else if c == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
            out.extend_from_slice(b"\"\"");
        } else if c == b'\'' && (b.get(i + 1) == Some(&b'\\') || b.get(i + 2) == Some(&b'\'')) {
            // A character literal (a lifetime has no closing quote).
            i += 1;
            while i < b.len() && b[i] != b'\'' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
            out.extend_from_slice(b"' '");
        } else {
            out.push(c);
            i += 1;
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

fn is_ident(c: u8) -> bool {
    c.is_ascii_alphanumeric() || c == b'_'
}

fn ident_before(b: &[u8], i: usize) -> bool {
    i > 0 && is_ident(b[i - 1])
}

/// `text` without its `#[cfg(test)] mod … { … }` blocks.
fn without_unit_tests(text: &str) -> String {
    let mut out = String::new();
    let mut rest = text;
    while let Some(at) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..at]);
        let after = rest[at + "#[cfg(test)]".len()..].trim_start();
        let is_mod = after.starts_with("mod ") || after.starts_with("pub mod ") || after.starts_with("pub(crate) mod ");
        match (is_mod, after.find('{'), after.find(';')) {
            (true, Some(open), semi) if semi.is_none_or(|s| s > open) => {
                let b = after.as_bytes();
                let mut depth = 0;
                let mut end = b.len();
                for (k, &c) in b.iter().enumerate().skip(open) {
                    if c == b'{' {
                        depth += 1;
                    } else if c == b'}' {
                        depth -= 1;
                        if depth == 0 {
                            end = k + 1;
                            break;
                        }
                    }
                }
                rest = &after[end..];
            }
            _ => {
                out.push_str("#[cfg(test)]");
                rest = &rest[at + "#[cfg(test)]".len()..];
            }
        }
    }
    out.push_str(rest);
    out
}

/// The child modules a file declares (`mod x;`, `pub mod x;`, `pub(crate) mod x;`).
fn children(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for line in text.lines() {
        let l = line.trim();
        let l = l.strip_prefix("pub(crate) ").or_else(|| l.strip_prefix("pub ")).unwrap_or(l);
        if let Some(name) = l.strip_prefix("mod ").and_then(|r| r.strip_suffix(';')) {
            out.insert(name.trim().to_string());
        }
    }
    out
}

/// A path as written: its segments (`crate`, `super`, `self` or a name first), the names of a
/// `{…}` group expanded into one path each.
fn parse_tree(b: &[u8], i: &mut usize, prefix: &[String], out: &mut Vec<Vec<String>>) {
    let mut segs = prefix.to_vec();
    loop {
        skip_ws(b, i);
        if *i < b.len() && b[*i] == b'{' {
            *i += 1;
            loop {
                skip_ws(b, i);
                if *i >= b.len() || b[*i] == b'}' {
                    *i += 1;
                    break;
                }
                parse_tree(b, i, &segs, out);
                skip_ws(b, i);
                if *i < b.len() && b[*i] == b',' {
                    *i += 1;
                }
            }
            return;
        }
        if *i < b.len() && b[*i] == b'*' {
            *i += 1;
            out.push(segs);
            return;
        }
        let start = *i;
        while *i < b.len() && is_ident(b[*i]) {
            *i += 1;
        }
        if *i == start {
            out.push(segs);
            return;
        }
        let name = String::from_utf8_lossy(&b[start..*i]).into_owned();
        if name != "self" || segs.is_empty() {
            segs.push(name);
        }
        let save = *i;
        skip_ws(b, i);
        if b.get(*i) == Some(&b':') && b.get(*i + 1) == Some(&b':') {
            *i += 2;
            continue;
        }
        *i = save;
        // `as name`, generics or anything else end the path.
        skip_ws(b, i);
        if b[*i..].starts_with(b"as ") {
            *i += 3;
            skip_ws(b, i);
            while *i < b.len() && is_ident(b[*i]) {
                *i += 1;
            }
        }
        out.push(segs);
        return;
    }
}

fn skip_ws(b: &[u8], i: &mut usize) {
    while *i < b.len() && b[*i].is_ascii_whitespace() {
        *i += 1;
    }
}

/// Every path in `text` that starts with `crate`, `super`, `self`, one of `roots` or a declared
/// child, with whether it is a re-export (`pub use` / `pub(crate) use`).
fn paths(text: &str, roots: &[&str], children: &BTreeSet<String>) -> Vec<(Vec<String>, bool)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if !is_ident(b[i]) || ident_before(b, i) || (i >= 2 && &b[i - 2..i] == b"::") {
            i += 1;
            continue;
        }
        let start = i;
        while i < b.len() && is_ident(b[i]) {
            i += 1;
        }
        let word = &text[start..i];
        let is_path = b.get(i) == Some(&b':') && b.get(i + 1) == Some(&b':');
        let known = matches!(word, "crate" | "super" | "self") || roots.contains(&word) || children.contains(word);
        if !(is_path && known) {
            continue;
        }
        let line_start = text[..start].rfind([';', '{', '}']).map_or(0, |k| k + 1);
        // What precedes the path in its statement, after any attribute (`#[cfg(…)] pub use …`).
        let head = text[line_start..start].rsplit(']').next().unwrap_or("").trim();
        let reexport = head.starts_with("pub use") || head.starts_with("pub(crate) use") || head.starts_with("pub(super) use");
        let mut found = Vec::new();
        let mut j = start;
        parse_tree(b, &mut j, &[], &mut found);
        i = j.max(i);
        out.extend(found.into_iter().map(|p| (p, reexport)));
    }
    out
}

struct Graph {
    files: BTreeMap<Module, File>,
    /// `(module, name)` → the absolute path a `pub use` gives that name.
    aliases: BTreeMap<(Module, String), Vec<String>>,
}

impl Graph {
    fn load(src: &Path) -> Graph {
        let mut paths = Vec::new();
        collect(src, &mut paths);
        let mut files = BTreeMap::new();
        for p in paths {
            let rel = p.strip_prefix(src).unwrap().to_path_buf();
            let module = module_of(&rel);
            let raw = std::fs::read_to_string(&p).unwrap();
            let text = without_unit_tests(&sanitise(&raw));
            let binary = module.first().is_some_and(|m| m == "cli" || m == "main");
            files.insert(module, File { path: rel, children: children(&text), text, binary });
        }
        let mut g = Graph { files, aliases: BTreeMap::new() };
        let mut aliases = BTreeMap::new();
        for (module, f) in &g.files {
            for (path, reexport) in g.raw_paths(f) {
                if reexport && let Some(abs) = g.absolute(module, f, &path) {
                    let name = abs.last().unwrap().clone();
                    aliases.insert((module.clone(), name), abs);
                }
            }
        }
        g.aliases = aliases;
        g
    }

    fn raw_paths(&self, f: &File) -> Vec<(Vec<String>, bool)> {
        let roots: &[&str] = if f.binary { &["permap"] } else { &[] };
        paths(&f.text, roots, &f.children)
    }

    /// `path` (as written in `module`) from the crate root.
    fn absolute(&self, module: &Module, f: &File, path: &[String]) -> Option<Vec<String>> {
        let mut base: Module = match path.first()?.as_str() {
            "crate" | "permap" => Vec::new(),
            "self" => module.clone(),
            "super" => module[..module.len().checked_sub(1)?].to_vec(),
            _ => {
                // A child module: `main.rs` is the binary's root, whose child is `cli`.
                let mut m = if module.as_slice() == ["main"] { Vec::new() } else { module.clone() };
                m.push(path[0].clone());
                return Some(m.into_iter().chain(path[1..].iter().cloned()).collect());
            }
        };
        let mut rest = &path[1..];
        while rest.first().is_some_and(|s| s == "super") {
            base.pop();
            rest = &rest[1..];
        }
        let _ = f;
        Some(base.into_iter().chain(rest.iter().cloned()).collect())
    }

    /// The file that defines what `abs` names: the longest module prefix that is a file, followed
    /// through `pub use` aliases.
    fn resolve(&self, abs: &[String]) -> Module {
        let mut abs = abs.to_vec();
        for _ in 0..16 {
            let k = (0..=abs.len()).rev().find(|&k| self.files.contains_key(&abs[..k])).unwrap_or(0);
            let module: Module = abs[..k].to_vec();
            match abs.get(k).and_then(|name| self.aliases.get(&(module.clone(), name.clone()))) {
                Some(target) if target.as_slice() != abs.as_slice() => {
                    abs = target.iter().cloned().chain(abs[k + 1..].iter().cloned()).collect();
                }
                _ => return module,
            }
        }
        panic!("the re-exports of {abs:?} do not end");
    }

    /// Every file's imports (re-exports excepted), by file.
    fn edges(&self) -> BTreeMap<Module, BTreeSet<Module>> {
        let mut edges: BTreeMap<Module, BTreeSet<Module>> = BTreeMap::new();
        for (module, f) in &self.files {
            let mine = edges.entry(module.clone()).or_default();
            for (path, reexport) in self.raw_paths(f) {
                if reexport {
                    continue;
                }
                if let Some(abs) = self.absolute(module, f, &path) {
                    let to = self.resolve(&abs);
                    if &to != module {
                        mine.insert(to);
                    }
                }
            }
        }
        edges
    }

    fn name(&self, m: &Module) -> String {
        self.files.get(m).map_or_else(|| m.join("::"), |f| format!("src/{}", f.path.display()))
    }
}

fn layer(m: &Module) -> usize {
    let top = m.first().map_or("lib", String::as_str);
    LAYERS.iter().position(|&l| l == top).unwrap_or_else(|| panic!("the top-level module `{top}` has no place in LAYERS"))
}

/// Every cycle of files, each once (as the list of its files).
fn cycles(edges: &BTreeMap<Module, BTreeSet<Module>>) -> Vec<Vec<Module>> {
    // Tarjan's strongly connected components; a component of two or more files is a cycle.
    struct State<'a> {
        edges: &'a BTreeMap<Module, BTreeSet<Module>>,
        index: BTreeMap<&'a Module, usize>,
        low: BTreeMap<&'a Module, usize>,
        stack: Vec<&'a Module>,
        on_stack: BTreeSet<&'a Module>,
        out: Vec<Vec<Module>>,
    }
    fn visit<'a>(s: &mut State<'a>, v: &'a Module) {
        let n = s.index.len();
        s.index.insert(v, n);
        s.low.insert(v, n);
        s.stack.push(v);
        s.on_stack.insert(v);
        for w in s.edges.get(v).into_iter().flatten() {
            let Some((w, _)) = s.edges.get_key_value(w) else { continue };
            if !s.index.contains_key(w) {
                visit(s, w);
                let l = s.low[w].min(s.low[v]);
                s.low.insert(v, l);
            } else if s.on_stack.contains(w) {
                let l = s.index[w].min(s.low[v]);
                s.low.insert(v, l);
            }
        }
        if s.low[v] == s.index[v] {
            let mut comp = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on_stack.remove(w);
                comp.push(w.clone());
                if w == v {
                    break;
                }
            }
            if comp.len() > 1 {
                comp.sort();
                s.out.push(comp);
            }
        }
    }
    let mut s = State {
        edges,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        out: Vec::new(),
    };
    for v in edges.keys() {
        if !s.index.contains_key(v) {
            visit(&mut s, v);
        }
    }
    s.out
}

fn graph() -> Graph {
    Graph::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"))
}

#[test]
fn every_import_points_down_the_layers() {
    let g = graph();
    let mut bad = Vec::new();
    for (from, tos) in g.edges() {
        for to in tos {
            if layer(&to) > layer(&from) {
                bad.push(format!("{} uses {} (a layer above it)", g.name(&from), g.name(&to)));
            }
        }
    }
    assert!(bad.is_empty(), "imports that point up:\n{}", bad.join("\n"));
}

#[test]
fn no_files_import_each_other() {
    let g = graph();
    let edges = g.edges();
    let found: Vec<String> =
        cycles(&edges).iter().map(|c| c.iter().map(|m| g.name(m)).collect::<Vec<_>>().join(" <-> ")).collect();
    assert!(found.is_empty(), "files that import each other (directly or round a cycle):\n{}", found.join("\n"));
}

#[test]
fn the_reader_sees_the_imports_it_must() {
    // The checks above pass only if the reader finds imports at all: known edges of the data path.
    let g = graph();
    let edges = g.edges();
    let has = |from: &[&str], to: &[&str]| {
        let m = |p: &[&str]| p.iter().map(|s| s.to_string()).collect::<Module>();
        edges.get(&m(from)).is_some_and(|t| t.contains(&m(to)))
    };
    assert!(has(&["eval", "cpu", "factors"], &["eval", "cpu", "lanes"]), "a `use super::…` import");
    assert!(has(&["sim", "moves"], &["planner"]), "a `use crate::…` import");
    assert!(has(&["sim", "experiment"], &["sim", "world"]), "a `use crate::sim::world::{{…}}` import");
    assert!(has(&["cli", "experiment"], &["sim", "config"]), "a `permap::sim::…` path through a re-export");
    assert!(has(&["eval"], &["eval", "bigvec"]), "a child module's path in code");
    assert!(g.files.len() > 80, "read {} files", g.files.len());
    // A unit-test module may use anything and is left out.
    assert!(!without_unit_tests("a\n#[cfg(test)]\nmod tests {\n use crate::sim::x; { }\n}\nb").contains("sim"));
}

#[test]
fn a_cycle_and_an_upward_import_are_found() {
    let m = |s: &str| s.split("::").map(String::from).collect::<Module>();
    let mut edges = BTreeMap::new();
    edges.insert(m("sim::a"), BTreeSet::from([m("sim::b")]));
    edges.insert(m("sim::b"), BTreeSet::from([m("sim::c")]));
    edges.insert(m("sim::c"), BTreeSet::from([m("sim::a")]));
    edges.insert(m("sim::d"), BTreeSet::from([m("sim::a")]));
    assert_eq!(cycles(&edges), vec![vec![m("sim::a"), m("sim::b"), m("sim::c")]]);
    assert!(layer(&m("calibrate::fit")) < layer(&m("sim::world")));
}
