//! The invariants of ARCHITECTURE.md that a reading of the sources can check. Every file is
//! parsed with `syn`; the module graph is built from its `use` trees and the `crate::`,
//! `super::` and `self::` paths in its items, expressions, types and macro bodies, each
//! resolved to the top-level module it names.

use proc_macro2::{TokenStream, TokenTree};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use syn::visit::Visit;

/// The one-way order, bottom first: a module may use itself and modules of a lower rank
/// only. Modules of one rank are peers and do not use each other. `import` and `ros` are
/// placed before they exist, so adding them changes no rule.
const ORDER: &[&[&str]] = &[
    &["error"],
    &["util"],
    &["store"],
    &["score", "embed", "site"],
    &["import"],
    &["survey"],
    &["sim"],
    &["report"],
    &["experiment"],
    &["label", "ros"],
    &["cli"],
];

/// Edges against the order that are being removed elsewhere. The test fails on any edge
/// not listed here, and on a listed edge that no longer occurs, so the list only shrinks.
const KNOWN: &[(&str, &str)] = &[];

fn rank(module: &str) -> Option<usize> {
    ORDER.iter().position(|layer| layer.contains(&module))
}

fn allowed(from: &str, to: &str) -> bool {
    from == to || matches!((rank(from), rank(to)), (Some(a), Some(b)) if b < a)
}

fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).expect("read a source directory") {
        let path = entry.expect("a directory entry").path();
        if path.is_dir() {
            out.extend(rust_files(&path));
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
    out.sort();
    out
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn parse(path: &Path) -> syn::File {
    let text = std::fs::read_to_string(path).expect("read a source file");
    syn::parse_file(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The module path of a file under `src/`: `src/a/b.rs` and `src/a/b/mod.rs` are `a::b`.
fn module_path(rel: &Path) -> Vec<String> {
    let mut segs: Vec<String> = rel
        .strip_prefix("src")
        .expect("a file under src/")
        .iter()
        .map(|s| s.to_string_lossy().trim_end_matches(".rs").to_string())
        .collect();
    if segs.last().is_some_and(|s| s == "mod") {
        segs.pop();
    }
    segs
}

/// One path that names the crate: where it is, and its segments from the crate root
/// (`crate` and `super` already resolved away).
#[derive(Debug, Clone)]
struct Ref {
    line: usize,
    segs: Vec<String>,
}

/// Collects the crate paths of one file. `root` is how the crate is named: `crate` inside
/// it, `reefscout` from tests, benches, examples and the fuzz crate.
struct Collector {
    root: &'static str,
    /// The module the visitor is in, inline `mod`s included.
    module: Vec<String>,
    refs: Vec<Ref>,
}

impl Collector {
    fn new(root: &'static str, module: Vec<String>) -> Self {
        Self {
            root,
            module,
            refs: Vec::new(),
        }
    }

    /// Resolves `segs` (as written) against the current module; paths into other crates
    /// and bare names are none of the graph's business.
    fn add(&mut self, line: usize, segs: &[String]) {
        let Some(first) = segs.first() else { return };
        let resolved: Vec<String> = if first == self.root {
            segs[1..].to_vec()
        } else if self.root == "crate" && (first == "super" || first == "self") {
            let ups = segs.iter().take_while(|s| *s == "super").count();
            let skip = if first == "self" { 1 } else { ups };
            if ups > self.module.len() {
                panic!("line {line}: {} climbs above the crate", segs.join("::"));
            }
            let mut base = self.module[..self.module.len() - ups].to_vec();
            base.extend(segs[skip..].iter().cloned());
            base
        } else {
            return;
        };
        if !resolved.is_empty() {
            self.refs.push(Ref {
                line,
                segs: resolved,
            });
        }
    }

    fn use_tree(&mut self, prefix: &mut Vec<String>, tree: &syn::UseTree) {
        match tree {
            syn::UseTree::Path(p) => {
                prefix.push(p.ident.to_string());
                self.use_tree(prefix, &p.tree);
                prefix.pop();
            }
            syn::UseTree::Name(n) => {
                let line = n.ident.span().start().line;
                if n.ident == "self" {
                    self.add(line, &prefix.clone());
                } else {
                    prefix.push(n.ident.to_string());
                    self.add(line, &prefix.clone());
                    prefix.pop();
                }
            }
            syn::UseTree::Rename(r) => {
                prefix.push(r.ident.to_string());
                self.add(r.ident.span().start().line, &prefix.clone());
                prefix.pop();
            }
            syn::UseTree::Glob(g) => {
                self.add(g.star_token.spans[0].start().line, &prefix.clone());
            }
            syn::UseTree::Group(g) => {
                for t in &g.items {
                    self.use_tree(prefix, t);
                }
            }
        }
    }

    /// `a::b::c` chains in a macro's tokens (`format!`, `vec!`, `macro_rules!` bodies).
    fn tokens(&mut self, tokens: TokenStream) {
        let flat: Vec<TokenTree> = tokens.into_iter().collect();
        let mut i = 0;
        while i < flat.len() {
            match &flat[i] {
                TokenTree::Group(g) => self.tokens(g.stream()),
                TokenTree::Ident(id) => {
                    let mut segs = vec![id.to_string()];
                    let line = id.span().start().line;
                    while let (Some(TokenTree::Punct(a)), Some(TokenTree::Punct(b))) =
                        (flat.get(i + 1), flat.get(i + 2))
                    {
                        let Some(TokenTree::Ident(next)) = flat.get(i + 3) else {
                            break;
                        };
                        if a.as_char() != ':' || b.as_char() != ':' {
                            break;
                        }
                        segs.push(next.to_string());
                        i += 3;
                    }
                    if segs.len() > 1 {
                        self.add(line, &segs);
                    }
                }
                _ => {}
            }
            i += 1;
        }
    }
}

impl<'ast> Visit<'ast> for Collector {
    fn visit_item_mod(&mut self, m: &'ast syn::ItemMod) {
        self.module.push(m.ident.to_string());
        syn::visit::visit_item_mod(self, m);
        self.module.pop();
    }

    fn visit_item_use(&mut self, u: &'ast syn::ItemUse) {
        let mut prefix = Vec::new();
        if u.leading_colon.is_some() {
            // `::name` is always another crate.
            return;
        }
        self.use_tree(&mut prefix, &u.tree);
    }

    fn visit_path(&mut self, p: &'ast syn::Path) {
        if p.leading_colon.is_none() {
            let segs: Vec<String> = p.segments.iter().map(|s| s.ident.to_string()).collect();
            let line = p.segments[0].ident.span().start().line;
            self.add(line, &segs);
        }
        syn::visit::visit_path(self, p);
    }

    fn visit_macro(&mut self, m: &'ast syn::Macro) {
        self.tokens(m.tokens.clone());
        syn::visit::visit_macro(self, m);
    }
}

/// The crate's top-level modules and the names its root re-exports (`crate::Error` is in
/// `error`), read from `src/lib.rs`.
struct CrateRoot {
    modules: BTreeSet<String>,
    reexports: BTreeMap<String, String>,
}

impl CrateRoot {
    fn read() -> Self {
        let lib = parse(&root().join("src/lib.rs"));
        let mut modules = BTreeSet::new();
        let mut reexports = BTreeMap::new();
        for item in &lib.items {
            match item {
                syn::Item::Mod(m) => {
                    modules.insert(m.ident.to_string());
                }
                syn::Item::Use(u) => {
                    // At the root, `use a::b` is `crate::a::b`.
                    let mut c = Collector::new("crate", Vec::new());
                    c.use_tree(&mut vec!["crate".to_string()], &u.tree);
                    for r in c.refs {
                        reexports.insert(r.segs.last().unwrap().clone(), r.segs[0].clone());
                    }
                }
                _ => {}
            }
        }
        Self { modules, reexports }
    }

    /// The top-level module a resolved path lands in.
    fn module_of(&self, segs: &[String]) -> String {
        if self.modules.contains(&segs[0]) {
            return segs[0].clone();
        }
        match self.reexports.get(&segs[0]) {
            Some(m) => m.clone(),
            None => panic!("crate::{} names no module of src/lib.rs", segs.join("::")),
        }
    }
}

/// One edge of the graph, where it was seen.
#[derive(Debug)]
struct Edge {
    from: String,
    to: String,
    segs: Vec<String>,
    at: String,
}

/// Every edge between top-level modules of `src/`, with the file and line that makes it.
/// The crate root (`lib.rs`) and the binary (`main.rs`) are above the graph.
fn module_edges() -> Vec<Edge> {
    let krate = CrateRoot::read();
    let mut edges = Vec::new();
    for file in rust_files(&root().join("src")) {
        let rel = file.strip_prefix(root()).unwrap().to_path_buf();
        let module = module_path(&rel);
        if module.len() == 1 && (module[0] == "lib" || module[0] == "main") {
            continue;
        }
        let from = module[0].clone();
        assert!(
            krate.modules.contains(&from),
            "{} is not under a module of src/lib.rs",
            rel.display()
        );
        let mut c = Collector::new("crate", module);
        c.visit_file(&parse(&file));
        for r in c.refs {
            let to = krate.module_of(&r.segs);
            if to != from {
                edges.push(Edge {
                    from: from.clone(),
                    to,
                    segs: r.segs.clone(),
                    at: format!("{}:{}: {}", rel.display(), r.line, r.segs.join("::")),
                });
            }
        }
    }
    edges
}

#[test]
fn every_module_has_a_place_in_the_order() {
    let unplaced: Vec<String> = CrateRoot::read()
        .modules
        .into_iter()
        .filter(|m| rank(m).is_none())
        .collect();
    assert!(
        unplaced.is_empty(),
        "modules missing from ORDER (and from ARCHITECTURE.md): {unplaced:?}"
    );
}

#[test]
fn modules_use_only_modules_before_them() {
    let edges = module_edges();
    assert!(edges.len() > 50, "only {} edges found", edges.len());
    let against: Vec<&Edge> = edges.iter().filter(|e| !allowed(&e.from, &e.to)).collect();
    let new: Vec<String> = against
        .iter()
        .filter(|e| !KNOWN.contains(&(e.from.as_str(), e.to.as_str())))
        .map(|e| format!("{} → {}  ({})", e.from, e.to, e.at))
        .collect();
    let stale: Vec<String> = KNOWN
        .iter()
        .filter(|(f, t)| !against.iter().any(|e| e.from == *f && e.to == *t))
        .map(|(f, t)| format!("{f} → {t}"))
        .collect();
    assert!(
        new.is_empty(),
        "edges against the module order:\n{}",
        new.join("\n")
    );
    assert!(
        stale.is_empty(),
        "KNOWN edges that no longer occur (remove them): {}",
        stale.join(", ")
    );
}

/// The collector resolves what the graph is built from: `use` trees, `super::` chains,
/// paths in expressions and types, macro bodies; and skips other crates.
#[test]
fn the_collector_resolves_each_kind_of_path() {
    let src = r#"
        use crate::store::{self, PatchStore};
        use super::super::site::Grid;
        use super::sibling;
        use ::anyhow::Context;
        use serde::Serialize;
        mod tests {
            use super::super::x;
        }
        fn f() -> crate::util::Paths {
            let e = crate::Error::input("a", "b");
            format!("{}", crate::report::name());
            self::g();
        }
    "#;
    let mut c = Collector::new("crate", vec!["survey".into(), "planner".into()]);
    c.visit_file(&syn::parse_file(src).unwrap());
    let got: Vec<String> = c.refs.iter().map(|r| r.segs.join("::")).collect();
    let want = [
        "store",
        "store::PatchStore",
        "site::Grid",
        "survey::sibling",
        "survey::x",
        "util::Paths",
        "Error::input",
        "report::name",
        "survey::planner::g",
    ];
    assert_eq!(got, want);
    let krate = CrateRoot::read();
    assert_eq!(krate.module_of(&["Error".into()]), "error");
}

/// Nothing outside `cli` (and `main.rs`) names it: neither the library nor the tests,
/// benches, examples and fuzz targets, which reach it as `reefscout::cli`.
#[test]
fn nothing_outside_cli_imports_cli() {
    let mut offenders: Vec<String> = module_edges()
        .into_iter()
        .filter(|e| e.to == "cli")
        .map(|e| e.at)
        .collect();
    for dir in ["tests", "benches", "examples", "fuzz/src"] {
        let dir = root().join(dir);
        if !dir.exists() {
            continue;
        }
        for file in rust_files(&dir) {
            let rel = file.strip_prefix(root()).unwrap().to_path_buf();
            let mut c = Collector::new("reefscout", Vec::new());
            c.visit_file(&parse(&file));
            offenders.extend(c.refs.iter().filter(|r| r.segs[0] == "cli").map(|r| {
                format!(
                    "{}:{}: reefscout::{}",
                    rel.display(),
                    r.line,
                    r.segs.join("::")
                )
            }));
        }
    }
    assert!(
        offenders.is_empty(),
        "imports of cli:\n{}",
        offenders.join("\n")
    );
}

/// What ground truth looks like from the library, by name: the site's areas and coverage,
/// the substrate labels, the label raster, the simulator's click simulation.
fn names_ground_truth(ident: &str) -> bool {
    matches!(
        ident,
        "gt" | "gt_total" | "cover" | "hard_substrate" | "simulate_clicks"
    ) || ident.contains("labels")
}

fn idents(tokens: TokenStream, out: &mut Vec<proc_macro2::Ident>) {
    for t in tokens {
        match t {
            TokenTree::Group(g) => idents(g.stream(), out),
            TokenTree::Ident(i) => out.push(i),
            _ => {}
        }
    }
}

#[test]
fn survey_never_reads_ground_truth() {
    let files = rust_files(&root().join("src/survey"));
    assert!(files.len() >= 5, "src/survey has {} files", files.len());
    let mut offenders = Vec::new();
    // By import: the simulator (which the order forbids as well) and the site with its
    // ground truth; the grid and cells of `site` are the vehicle's too.
    for e in module_edges().iter().filter(|e| e.from == "survey") {
        let reads_site = e.to == "site" && e.segs.get(1).is_some_and(|s| s == "Site");
        if e.to == "sim" || reads_site {
            offenders.push(e.at.clone());
        }
    }
    // By name, anywhere in the code (comments are not tokens; doc comments are strings).
    for file in files {
        let text = std::fs::read_to_string(&file).unwrap();
        let tokens: TokenStream = text.parse().expect("tokenize a source file");
        let mut all = Vec::new();
        idents(tokens, &mut all);
        for i in all.iter().filter(|i| names_ground_truth(&i.to_string())) {
            let rel = file.strip_prefix(root()).unwrap().display().to_string();
            offenders.push(format!("{rel}:{}: {i}", i.span().start().line));
        }
    }
    assert!(
        offenders.is_empty(),
        "survey reads ground truth:\n{}",
        offenders.join("\n")
    );
}
