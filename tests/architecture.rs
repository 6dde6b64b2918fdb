//! The crate's layering, checked: every top-level module of `src/` imports
//! only from its own layer or the layers below (see `src/lib.rs` and
//! `docs/architecture.md`), and no modules import each other in a loop.
//!
//! The module graph in `docs/architecture.md` is generated from the code by
//! this test: `MAGHT_UPDATE_ARCHITECTURE=1 cargo test --test architecture`
//! rewrites it; otherwise the test fails when the document is stale.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

/// The layers, bottom first, and their modules.
const LAYERS: &[(&str, &[&str])] = &[
    (
        "basic types",
        &[
            "error",
            "validate",
            "stats",
            "transform",
            "trajectory",
            "layout",
            "prefetch",
        ],
    ),
    ("data", &["map", "recording", "mag_bias"]),
    (
        "the paper's stages",
        &[
            "features",
            "vote",
            "cluster",
            "estimate",
            "refine",
            "confidence",
        ],
    ),
    (
        "localization",
        &["params", "localizer", "gpu", "backend", "bias_refine"],
    ),
    (
        "files and consumers",
        &["io", "eval", "pf", "align", "batch", "shard"],
    ),
    ("simulation", &["sim"]),
    (
        "applications",
        &["bench", "experiment", "plot", "testkit", "cli"],
    ),
];

/// The layer index of each module.
fn layer_of() -> BTreeMap<&'static str, usize> {
    LAYERS
        .iter()
        .enumerate()
        .flat_map(|(i, (_, mods))| mods.iter().map(move |m| (*m, i)))
        .collect()
}

/// Every `.rs` file under `dir`.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in fs::read_dir(dir).expect("src/ is readable") {
        let path = entry.expect("a directory entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The text without comments and without `#[cfg(test)] mod … { … }` blocks
/// (tests may use anything).
fn code_only(text: &str) -> String {
    let no_comments: String = text
        .lines()
        .map(|l| l.find("//").map_or(l, |i| &l[..i]))
        .collect::<Vec<_>>()
        .join("\n");
    let mut out = String::new();
    let mut rest = no_comments.as_str();
    while let Some(i) = rest.find("#[cfg(test)]") {
        let after = &rest[i + "#[cfg(test)]".len()..];
        let trimmed = after.trim_start();
        if !trimmed.starts_with("mod ") {
            out.push_str(&rest[..i + "#[cfg(test)]".len()]);
            rest = after;
            continue;
        }
        out.push_str(&rest[..i]);
        let Some(open) = after.find('{') else { break };
        let mut depth = 0usize;
        let mut end = after.len();
        for (k, c) in after[open..].char_indices() {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = open + k + 1;
                        break;
                    }
                }
                _ => {}
            }
        }
        rest = &after[end..];
    }
    out.push_str(rest);
    out
}

/// The top-level modules a piece of code names through `root::…` (`crate`
/// in the library, `maght` in the binary's `cli`); items re-exported at the
/// root (`crate::Error`) are not modules.
fn references(code: &str, root: &str) -> BTreeSet<String> {
    let mut refs = BTreeSet::new();
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    let prefix = format!("{root}::");
    let module = |name: String| name.chars().next().is_some_and(|c| c.is_ascii_lowercase());
    for (i, _) in code.match_indices(&prefix) {
        let after = &code[i + prefix.len()..];
        if let Some(group) = after.strip_prefix('{') {
            let group = &group[..group.find('}').unwrap_or(group.len())];
            for item in group.split(',') {
                let name = ident(item.trim());
                if module(name.clone()) {
                    refs.insert(name);
                }
            }
        } else {
            let name = ident(after);
            if module(name.clone()) {
                refs.insert(name);
            }
        }
    }
    refs
}

/// The module graph of `src/`: for each top-level module, the other
/// top-level modules it uses. The binary's `cli` counts as a module; the
/// crate roots (`lib.rs`, `main.rs`) do not.
fn module_graph() -> BTreeMap<String, BTreeSet<String>> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for file in files {
        let rel = file.strip_prefix(&src).expect("under src/");
        let first = rel
            .components()
            .next()
            .expect("a path component")
            .as_os_str()
            .to_string_lossy()
            .into_owned();
        let module = first.strip_suffix(".rs").unwrap_or(&first).to_string();
        if module == "lib" || module == "main" {
            continue;
        }
        let text = fs::read_to_string(&file).expect("a readable source file");
        let root = if module == "cli" { "maght" } else { "crate" };
        let entry = graph.entry(module.clone()).or_default();
        for r in references(&code_only(&text), root) {
            if r != module {
                entry.insert(r);
            }
        }
    }
    graph
}

/// The modules of every cycle (strongly connected components of more than
/// one module), by Tarjan's algorithm.
fn cycles(graph: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    struct Tarjan<'a> {
        graph: &'a BTreeMap<String, BTreeSet<String>>,
        index: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        stack: Vec<&'a str>,
        on_stack: BTreeSet<&'a str>,
        out: Vec<Vec<String>>,
    }
    impl<'a> Tarjan<'a> {
        fn visit(&mut self, v: &'a str) {
            let n = self.index.len();
            self.index.insert(v, n);
            self.low.insert(v, n);
            self.stack.push(v);
            self.on_stack.insert(v);
            for w in self.graph.get(v).into_iter().flatten() {
                let w = w.as_str();
                if !self.graph.contains_key(w) {
                    continue;
                }
                if !self.index.contains_key(w) {
                    self.visit(w);
                    let lw = self.low[w];
                    let lv = self.low.get_mut(v).expect("visited");
                    *lv = (*lv).min(lw);
                } else if self.on_stack.contains(w) {
                    let iw = self.index[w];
                    let lv = self.low.get_mut(v).expect("visited");
                    *lv = (*lv).min(iw);
                }
            }
            if self.low[v] == self.index[v] {
                let mut component = Vec::new();
                while let Some(w) = self.stack.pop() {
                    self.on_stack.remove(w);
                    component.push(w.to_string());
                    if w == v {
                        break;
                    }
                }
                if component.len() > 1 {
                    component.sort();
                    self.out.push(component);
                }
            }
        }
    }
    let mut t = Tarjan {
        graph,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        out: Vec::new(),
    };
    for v in graph.keys() {
        if !t.index.contains_key(v.as_str()) {
            t.visit(v);
        }
    }
    t.out
}

/// The graph as markdown: one line per layer and module with what it uses,
/// and a Mermaid drawing of the layers.
fn markdown(graph: &BTreeMap<String, BTreeSet<String>>) -> String {
    let mut s = String::from("| layer | module | uses |\n| --- | --- | --- |\n");
    for (i, (name, mods)) in LAYERS.iter().enumerate() {
        for m in *mods {
            let uses: Vec<&str> = graph
                .get(*m)
                .map(|u| u.iter().map(String::as_str).collect())
                .unwrap_or_default();
            s.push_str(&format!(
                "| {} {name} | `{m}` | {} |\n",
                i + 1,
                if uses.is_empty() {
                    "–".to_string()
                } else {
                    uses.join(", ")
                }
            ));
        }
    }
    s.push_str("\n```mermaid\nflowchart BT\n");
    for (i, (name, mods)) in LAYERS.iter().enumerate() {
        s.push_str(&format!("  subgraph L{} [\"{} {name}\"]\n", i + 1, i + 1));
        for m in *mods {
            s.push_str(&format!("    {m}\n"));
        }
        s.push_str("  end\n");
    }
    for (m, uses) in graph {
        for u in uses {
            s.push_str(&format!("  {m} --> {u}\n"));
        }
    }
    s.push_str("```\n");
    s
}

#[test]
fn modules_import_only_from_their_layer_or_below_and_never_in_a_loop() {
    let graph = module_graph();
    let layer = layer_of();
    for m in graph.keys() {
        assert!(
            layer.contains_key(m.as_str()),
            "module `{m}` is in no layer of tests/architecture.rs: add it to LAYERS \
             (and to docs/architecture.md)"
        );
    }
    let mut upward = Vec::new();
    for (m, uses) in &graph {
        for u in uses {
            let (Some(&lm), Some(&lu)) = (layer.get(m.as_str()), layer.get(u.as_str())) else {
                continue;
            };
            if lu > lm {
                upward.push(format!(
                    "`{m}` (layer {}) uses `{u}` (layer {})",
                    lm + 1,
                    lu + 1
                ));
            }
        }
    }
    assert!(
        upward.is_empty(),
        "imports from above:\n{}",
        upward.join("\n")
    );
    let loops = cycles(&graph);
    assert!(
        loops.is_empty(),
        "modules that import each other: {loops:?}"
    );
}

#[test]
fn the_checker_sees_imports_and_loops() {
    // The parser: `use crate::a::b`, groups, paths in code; not comments or
    // test modules.
    let code = code_only(
        "use crate::{map::MagneticMap, io};\n// crate::sim\nfn f() -> crate::Result<()> { crate::stats::median(&[]); }\n\
         #[cfg(test)]\nmod tests { use crate::testkit; }\n",
    );
    let refs: Vec<String> = references(&code, "crate").into_iter().collect();
    assert_eq!(refs, ["io", "map", "stats"]);
    // A loop of two modules is found; a chain is not a loop.
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    g.entry("a".into()).or_default().insert("b".into());
    g.entry("b".into()).or_default().insert("c".into());
    g.entry("c".into()).or_default();
    assert!(cycles(&g).is_empty());
    g.entry("c".into()).or_default().insert("b".into());
    assert_eq!(cycles(&g), vec![vec!["b".to_string(), "c".to_string()]]);
}

#[test]
fn architecture_document_shows_the_current_graph() {
    const START: &str = "<!-- module graph: generated by tests/architecture.rs -->\n";
    const END: &str = "<!-- end of module graph -->\n";
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/architecture.md");
    let doc = fs::read_to_string(&path).expect("docs/architecture.md exists");
    let (Some(i), Some(j)) = (doc.find(START), doc.find(END)) else {
        panic!("docs/architecture.md lacks the generated module graph markers");
    };
    let current = markdown(&module_graph());
    let updated = format!("{}{START}{current}{}", &doc[..i], &doc[j..]);
    if std::env::var("MAGHT_UPDATE_ARCHITECTURE").is_ok_and(|v| v == "1") {
        fs::write(&path, updated).expect("docs/architecture.md is writable");
    } else {
        assert!(
            doc[i + START.len()..j] == current,
            "docs/architecture.md's module graph is stale: run \
             MAGHT_UPDATE_ARCHITECTURE=1 cargo test --test architecture"
        );
    }
}
