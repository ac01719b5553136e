//! The house rules of the source tree, checked: no source file over 1 200 lines, no function
//! outside tests over 150 lines, no import circle between the modules of a crate, and the CLI
//! crate (`launch/src`) under 3 000 lines: library logic lives in library crates.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const MAX_FILE_LINES: usize = 1200;
const MAX_FN_LINES: usize = 150;
const MAX_CLI_LINES: usize = 3000;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every `.rs` file under `dir`, build output and fuzzing targets aside.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        let name = e.file_name().to_string_lossy().to_string();
        if p.is_dir() {
            if !matches!(name.as_str(), "target" | ".git" | "fuzz" | "data")
                && !name.starts_with('.')
            {
                rust_files(&p, out);
            }
        } else if name.ends_with(".rs") {
            out.push(p);
        }
    }
}

/// A line with its string and char literals and its comment removed (enough for braces and
/// paths).
fn code_of(line: &str) -> String {
    let c: Vec<char> = line.chars().collect();
    let mut out = String::new();
    let mut i = 0;
    while i < c.len() {
        match c[i] {
            '"' => {
                // To the closing quote (escapes skipped); a string left open ends the line.
                i += 1;
                while i < c.len() && c[i] != '"' {
                    i += if c[i] == '\\' { 2 } else { 1 };
                }
                out.push_str("\"\"");
            }
            // A char literal ('{', '\'') is no brace; a lifetime ('a) stays.
            '\'' if c.get(i + 2) == Some(&'\'') => i += 2,
            '\'' if c.get(i + 1) == Some(&'\\') && c.get(i + 3) == Some(&'\'') => i += 3,
            '/' if c.get(i + 1) == Some(&'/') => break,
            x => out.push(x),
        }
        i += 1;
    }
    out
}

/// The text before the file's `#[cfg(test)] mod tests` (a file of tests: nothing).
fn outside_tests(path: &Path, text: &str) -> Vec<String> {
    let name = path.to_string_lossy();
    if name.contains("/tests/") || name.ends_with("/tests.rs") {
        return vec![];
    }
    let mut lines = vec![];
    let all: Vec<&str> = text.lines().collect();
    for (i, l) in all.iter().enumerate() {
        if l.trim() == "#[cfg(test)]"
            && all
                .get(i + 1)
                .is_some_and(|n| n.trim_start().starts_with("mod ") && n.ends_with('{'))
        {
            break;
        }
        lines.push(code_of(l));
    }
    lines
}

/// (file, first line, length, name) of every function longer than `max` lines.
fn long_functions(path: &Path, lines: &[String], max: usize) -> Vec<String> {
    let mut found = vec![];
    for (i, l) in lines.iter().enumerate() {
        let t = l.trim_start();
        let t = t.strip_prefix("pub ").unwrap_or(t);
        let t = t.strip_prefix("pub(crate) ").unwrap_or(t);
        let t = t.strip_prefix("pub(super) ").unwrap_or(t);
        let t = t.strip_prefix("const ").unwrap_or(t);
        let t = t.strip_prefix("unsafe ").unwrap_or(t);
        let Some(rest) = t.strip_prefix("fn ") else {
            continue;
        };
        let name: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        let mut depth = 0i64;
        let mut started = false;
        for (j, m) in lines.iter().enumerate().skip(i) {
            if !started && m.contains(';') && !m.contains('{') {
                break;
            }
            for c in m.chars() {
                match c {
                    '{' => {
                        depth += 1;
                        started = true;
                    }
                    '}' => depth -= 1,
                    _ => {}
                }
            }
            if started && depth == 0 {
                let n = j - i + 1;
                if n > max {
                    found.push(format!("{}:{} {name}: {n} lines", path.display(), i + 1));
                }
                break;
            }
        }
    }
    found
}

/// The module path of a file of a crate's `src/`.
fn module_of(src: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src).expect("a file of the crate");
    let mut parts: Vec<String> = rel
        .with_extension("")
        .iter()
        .map(|p| p.to_string_lossy().to_string())
        .collect();
    if matches!(
        parts.last().map(String::as_str),
        Some("mod" | "lib" | "main")
    ) {
        parts.pop();
    }
    parts
}

/// The `crate::`/`super::` paths a file names, resolved to module paths.
fn named_paths(module: &[String], lines: &[String]) -> Vec<Vec<String>> {
    let mut out = vec![];
    for l in lines {
        for (k, _) in l.match_indices("crate::").chain(l.match_indices("super::")) {
            let before = l[..k].chars().last();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
                continue;
            }
            let path: String = l[k..]
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':')
                .collect();
            let segs: Vec<&str> = path.split("::").filter(|s| !s.is_empty()).collect();
            let mut base: Vec<String> = module.to_vec();
            let mut rest = &segs[..];
            if segs.first() == Some(&"crate") {
                base.clear();
                rest = &segs[1..];
            } else {
                // `super` of a file module is its parent; of `x/mod.rs` too (the module is x).
                while rest.first() == Some(&"super") {
                    base.pop();
                    rest = &rest[1..];
                }
            }
            base.extend(rest.iter().map(|s| s.to_string()));
            out.push(base);
        }
    }
    out
}

/// Import circles between the modules of the crate at `src` (a module using its parent's or
/// its child's items is no circle).
fn circles(src: &Path) -> Vec<String> {
    let mut files = vec![];
    rust_files(src, &mut files);
    let mut mods: BTreeMap<Vec<String>, Vec<String>> = BTreeMap::new();
    for f in &files {
        let text = std::fs::read_to_string(f).expect("a readable source file");
        mods.insert(module_of(src, f), outside_tests(f, &text));
    }
    let names: BTreeSet<Vec<String>> = mods.keys().cloned().collect();
    let mut edges: BTreeMap<Vec<String>, BTreeSet<Vec<String>>> = BTreeMap::new();
    for (m, lines) in &mods {
        let e = edges.entry(m.clone()).or_default();
        for p in named_paths(m, lines) {
            let Some(target) = (0..=p.len())
                .rev()
                .map(|k| p[..k].to_vec())
                .find(|q| names.contains(q))
            else {
                continue;
            };
            if target.starts_with(m) || m.starts_with(&target) {
                continue;
            }
            e.insert(target);
        }
    }
    // A circle: two modules that reach each other.
    let reach = |from: &Vec<String>| -> BTreeSet<Vec<String>> {
        let mut seen = BTreeSet::new();
        let mut todo = vec![from.clone()];
        while let Some(x) = todo.pop() {
            for y in edges.get(&x).into_iter().flatten() {
                if seen.insert(y.clone()) {
                    todo.push(y.clone());
                }
            }
        }
        seen
    };
    let mut found = vec![];
    for a in edges.keys() {
        for b in edges.get(a).into_iter().flatten() {
            if a < b && reach(b).contains(a) {
                found.push(format!(
                    "{}: {} <-> {}",
                    src.display(),
                    a.join("::"),
                    b.join("::")
                ));
            }
        }
    }
    found
}

#[test]
fn the_house_rules_hold() {
    let root = root();
    let mut files = vec![];
    rust_files(&root, &mut files);
    assert!(files.len() > 50, "found only {} source files", files.len());
    let mut broken = vec![];
    let mut cli_lines = 0;
    let mut crates = BTreeSet::new();
    for f in &files {
        let text = std::fs::read_to_string(f).expect("a readable source file");
        let n = text.lines().count();
        if n > MAX_FILE_LINES {
            broken.push(format!(
                "{}: {n} lines (at most {MAX_FILE_LINES})",
                f.display()
            ));
        }
        if f.starts_with(root.join("launch/src")) {
            cli_lines += n;
        }
        broken.extend(long_functions(f, &outside_tests(f, &text), MAX_FN_LINES));
        if let Some(src) = f
            .ancestors()
            .find(|a| a.file_name().is_some_and(|n| n == "src"))
            .filter(|s| s.parent().is_some_and(|c| c.join("Cargo.toml").is_file()))
        {
            crates.insert(src.to_path_buf());
        }
    }
    if cli_lines > MAX_CLI_LINES {
        broken.push(format!(
            "launch/src: {cli_lines} lines (at most {MAX_CLI_LINES}: library logic belongs in a library crate)"
        ));
    }
    assert!(crates.len() >= 8, "found only {} crates", crates.len());
    for src in &crates {
        broken.extend(circles(src));
    }
    assert!(broken.is_empty(), "{}", broken.join("\n"));
}

#[test]
fn the_checks_see_what_they_are_for() {
    // A function of 160 lines, a circle between two modules: each check finds its own.
    let long: Vec<String> = std::iter::once("fn big() {".to_string())
        .chain((0..158).map(|_| "    let x = 1;".to_string()))
        .chain(std::iter::once("}".to_string()))
        .collect();
    assert_eq!(
        long_functions(Path::new("x.rs"), &long, MAX_FN_LINES).len(),
        1
    );
    assert!(long_functions(Path::new("x.rs"), &long[..100], MAX_FN_LINES).is_empty());
    let dir = std::env::temp_dir().join(format!("twip-house-{}", std::process::id()));
    let src = dir.join("src");
    std::fs::create_dir_all(&src).unwrap();
    std::fs::write(dir.join("Cargo.toml"), "").unwrap();
    std::fs::write(src.join("lib.rs"), "mod a;\nmod b;\n").unwrap();
    std::fs::write(src.join("a.rs"), "use crate::b::B;\npub struct A;\n").unwrap();
    std::fs::write(src.join("b.rs"), "pub struct B(crate::a::A);\n").unwrap();
    let found = circles(&src);
    std::fs::write(src.join("b.rs"), "pub struct B;\n").unwrap();
    let none = circles(&src);
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(none.is_empty(), "{none:?}");
    // A brace or a path in a string or a comment is neither.
    assert_eq!(
        code_of(r#"let s = "{ crate::x }"; // crate::y {"#),
        r#"let s = ""; "#
    );
}
