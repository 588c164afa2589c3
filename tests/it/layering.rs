//! The layers hold: every `crate::` path in `src/` names a module that ARCHITECTURE.md's code map
//! lets its module depend on, and every external crate a module uses is one its row names (or one
//! of the foundation crates the map lets every module use). The "may depend on" column is read from
//! the document itself, so the document is true by construction: an import the map forbids fails
//! here, and so does a module the map does not list, or a crate a row names that its module never
//! uses.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// Top-level modules of the library, from the files and folders under `src/`.
fn modules() -> BTreeSet<String> {
    std::fs::read_dir(Path::new(ROOT).join("src"))
        .unwrap()
        .filter_map(|e| {
            let e = e.unwrap();
            let name = e.file_name().into_string().unwrap();
            if e.file_type().unwrap().is_dir() {
                Some(name)
            } else {
                name.strip_suffix(".rs").filter(|n| !matches!(*n, "lib" | "main")).map(str::to_string)
            }
        })
        .collect()
}

/// `module -> what it may depend on`, from the code map's rows whose first cell names `src/` paths.
fn allowed(known: &BTreeSet<String>) -> BTreeMap<String, BTreeSet<String>> {
    let doc = std::fs::read_to_string(Path::new(ROOT).join("ARCHITECTURE.md")).unwrap();
    let mut map = BTreeMap::new();
    for line in doc.lines().filter(|l| l.starts_with("| `src/")) {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        let (paths, deps) = (cells[1], cells[cells.len() - 2]);
        let may: BTreeSet<String> = backticked(deps).filter(|d| known.contains(d)).collect();
        for path in backticked(paths) {
            let module = path.trim_start_matches("src/").trim_end_matches('/').trim_end_matches(".rs");
            map.insert(module.to_string(), may.clone());
        }
    }
    map
}

/// The external crates a `src/` row names in its "may depend on" cell, and the foundation crates
/// every module may use (the line of the document that starts with `FOUNDATION`).
fn allowed_crates(deps: &BTreeSet<String>) -> (BTreeMap<String, BTreeSet<String>>, BTreeSet<String>) {
    let doc = std::fs::read_to_string(Path::new(ROOT).join("ARCHITECTURE.md")).unwrap();
    let foundation_line =
        doc.lines().find(|l| l.starts_with(FOUNDATION)).expect("the foundation crates line");
    let foundation = crate_words(&foundation_line[FOUNDATION.len()..], deps);
    let mut map = BTreeMap::new();
    for line in doc.lines().filter(|l| l.starts_with("| `src/")) {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        let crates = crate_words(cells[cells.len() - 2], deps);
        for path in backticked(cells[1]) {
            let module = path.trim_start_matches("src/").trim_end_matches('/').trim_end_matches(".rs");
            map.insert(module.to_string(), crates.clone());
        }
    }
    (map, foundation)
}

const FOUNDATION: &str = "Foundation crates, which every module may use:";

/// The crate names in a list like "crowdsim::features, ort (why), `onnx`": words outside backticks
/// and parentheses that name a dependency (`-` read as `_`), each cut at its first `::`.
fn crate_words(cell: &str, deps: &BTreeSet<String>) -> BTreeSet<String> {
    let mut plain = String::new();
    let (mut depth, mut ticked) = (0, false);
    for c in cell.chars() {
        match c {
            '(' => depth += 1,
            ')' => depth -= 1,
            '`' => ticked = !ticked,
            c if depth == 0 && !ticked => plain.push(c),
            _ => {}
        }
    }
    plain
        .split([',', ';', ' ', '.'])
        .map(|w| w.split("::").next().unwrap().replace('-', "_"))
        .filter(|w| deps.contains(w))
        .collect()
}

/// The library's dependencies, from Cargo.toml's `[dependencies]` (names with `_` for `-`).
fn dependencies() -> BTreeSet<String> {
    let manifest = std::fs::read_to_string(Path::new(ROOT).join("Cargo.toml")).unwrap();
    let table = manifest.split("\n[dependencies]\n").nth(1).unwrap();
    let table = table.split("\n[").next().unwrap();
    table
        .lines()
        .filter_map(|l| l.split_once('=').map(|(name, _)| name.trim()))
        .filter(|name| !name.is_empty() && !name.starts_with('#'))
        .map(|name| name.trim_end_matches(".workspace").replace('-', "_"))
        .collect()
}

/// The external crates `code` uses: `name::` paths and `use name` items for each of `deps`.
fn crates_used(code: &str, deps: &BTreeSet<String>) -> BTreeSet<String> {
    let word = |c: char| c.is_alphanumeric() || c == '_';
    deps.iter()
        .filter(|dep| {
            code.match_indices(dep.as_str()).any(|(i, _)| {
                let before = code[..i].chars().last();
                let after = &code[i + dep.len()..];
                !before.is_some_and(|c| word(c) || c == ':')
                    && (after.starts_with("::")
                        || (code[..i].trim_end().ends_with("use") && !after.starts_with(|c: char| word(c))))
            })
        })
        .cloned()
        .collect()
}

/// The words between backticks, each cut at its first `::` (`crowdsim::cadrl` -> `crowdsim`).
fn backticked(cell: &str) -> impl Iterator<Item = String> + '_ {
    cell.split('`').skip(1).step_by(2).map(|w| w.split("::").next().unwrap().to_string())
}

/// The code of a file without its comments (`//` to the end of the line; string contents kept).
fn code(text: &str) -> String {
    text.lines().map(|l| l.find("//").map_or(l, |i| &l[..i])).collect::<Vec<_>>().join("\n")
}

/// The first segment of every `crate::` path in `code`, groups (`crate::{a, b::{c, d}}`) included.
fn crate_paths(code: &str) -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    let mut rest = code;
    while let Some(i) = rest.find("crate::") {
        let before = rest[..i].chars().last();
        rest = &rest[i + "crate::".len()..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
            continue;
        }
        if let Some(group) = rest.strip_prefix('{') {
            let mut depth = 1;
            let mut item_start = true;
            for (j, c) in group.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' => depth -= 1,
                    ',' if depth == 1 => item_start = true,
                    c if item_start && depth == 1 && (c.is_alphanumeric() || c == '_') => {
                        found.insert(ident(&group[j..]));
                        item_start = false;
                    }
                    _ => {}
                }
                if depth == 0 {
                    break;
                }
            }
        } else {
            found.insert(ident(rest));
        }
    }
    found
}

fn ident(s: &str) -> String {
    s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect()
}

/// Every `.rs` file under `dir`, recursively (also the walk of the metric-name test).
pub(crate) fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// Every library file under `src/` but `lib.rs` and `main.rs`: its path there, its top-level
/// module, and its code without comments.
fn module_files() -> Vec<(String, String, String)> {
    let src = Path::new(ROOT).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files
        .into_iter()
        .filter_map(|file| {
            let rel = file.strip_prefix(&src).unwrap().to_string_lossy().into_owned();
            let module = rel.split('/').next().unwrap().trim_end_matches(".rs").to_string();
            let text = std::fs::read_to_string(&file).unwrap();
            (!matches!(module.as_str(), "lib" | "main")).then(|| (rel, module, code(&text)))
        })
        .collect()
}

#[test]
fn every_import_is_one_the_code_map_allows() {
    let known = modules();
    let allowed = allowed(&known);
    let unmapped: Vec<&String> = known.iter().filter(|m| !allowed.contains_key(*m)).collect();
    assert!(unmapped.is_empty(), "modules missing from ARCHITECTURE.md's code map: {unmapped:?}");

    let mut wrong = Vec::new();
    for (rel, module, code) in module_files() {
        let may = &allowed[&module];
        for dep in crate_paths(&code) {
            if dep != module && known.contains(&dep) && !may.contains(&dep) {
                wrong.push(format!("src/{rel} uses crate::{dep}, which `{module}` may not depend on"));
            }
        }
    }
    assert!(wrong.is_empty(), "imports against ARCHITECTURE.md's code map:\n{}", wrong.join("\n"));
}

#[test]
fn every_external_crate_is_one_the_code_map_names() {
    let deps = dependencies();
    let (rows, foundation) = allowed_crates(&deps);
    let mut used: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut wrong = Vec::new();
    for (rel, module, code) in module_files() {
        let named = rows.get(&module).unwrap_or_else(|| panic!("`{module}` has no row in the code map"));
        for dep in crates_used(&code, &deps) {
            if !named.contains(&dep) && !foundation.contains(&dep) {
                wrong.push(format!("src/{rel} uses the crate {dep}, which `{module}`'s row does not name"));
            }
            used.entry(module.clone()).or_default().insert(dep);
        }
    }
    for (module, named) in &rows {
        for dep in named.iter().filter(|d| !used.get(module).is_some_and(|u| u.contains(*d))) {
            wrong.push(format!("`{module}`'s row names the crate {dep}, which it never uses"));
        }
    }
    assert!(wrong.is_empty(), "external crates against ARCHITECTURE.md's code map:\n{}", wrong.join("\n"));
}

#[test]
fn the_crate_reader_sees_paths_and_uses_and_skips_backticks() {
    let deps: BTreeSet<String> = ["ort", "sqlx", "serde", "crowdsim", "tokio"].map(String::from).into();
    let found = crates_used(
        &code("use ort::session;\nlet x = sqlx::query(q);\nuse serde;\nmy_tokio::x; // tokio::y"),
        &deps,
    );
    assert_eq!(found, ["ort", "serde", "sqlx"].map(String::from).into());
    let cell = "crowdsim::features, ort (not sqlx), `onnx`";
    assert_eq!(crate_words(cell, &deps), ["crowdsim", "ort"].map(String::from).into());
}

#[test]
fn the_path_reader_sees_groups_and_ignores_other_crates() {
    let text = "use crate::{a::X, b::{c, d}, e};\nlet x = crate::f::g(); other_crate::h; // crate::i\n";
    let found = crate_paths(&code(text));
    assert_eq!(found, ["a", "b", "e", "f"].map(String::from).into());
    assert_eq!(backticked("`crowdsim::cadrl`, `ort`, nothing").collect::<Vec<_>>(), ["crowdsim", "ort"]);
}
