//! ARCHITECTURE.md's import order, checked: every `crate::` path in a module of `src/` names a
//! module before it in the order (the modules' tests, which may reach anything, aside).

use std::path::{Path, PathBuf};

/// The order ARCHITECTURE.md states after "Import order".
fn stated_order() -> Vec<String> {
    let doc = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("ARCHITECTURE.md")).unwrap();
    let start = doc.find("Import order").expect("ARCHITECTURE.md states the import order");
    let paragraph = &doc[start..doc[start..].find("\n\n").map_or(doc.len(), |end| start + end)];
    let after = &paragraph[paragraph.find("):").expect("the order follows its parenthesis") + 2..];
    after.split('`').skip(1).step_by(2).map(str::to_string).collect()
}

fn rust_files(path: &Path, files: &mut Vec<PathBuf>) {
    if path.is_dir() {
        for entry in std::fs::read_dir(path).unwrap() {
            rust_files(&entry.unwrap().path(), files);
        }
    } else if path.is_file() && path.extension().is_some_and(|e| e == "rs") {
        files.push(path.to_path_buf());
    }
}

/// The top-level modules `text` names by `crate::`, its `#[cfg(test)] mod tests` left out. The
/// macros `kernel_params!` and `kernel_bindings!` are exported at the crate's root by `gpu`.
fn imports(text: &str) -> Vec<String> {
    let code = text.find("#[cfg(test)]\nmod tests").map_or(text, |end| &text[..end]);
    let mut names = Vec::new();
    for (at, _) in code.match_indices("crate::") {
        let name: String = code[at + 7..].chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
        let name = if name.starts_with("kernel_") { "gpu".to_string() } else { name };
        if !name.is_empty() && !names.contains(&name) {
            names.push(name);
        }
    }
    names
}

#[test]
fn every_import_follows_the_stated_order() {
    let order = stated_order();
    assert!(order.len() >= 8 && order.contains(&"pipeline".to_string()), "{order:?}");
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut breaches = Vec::new();
    for (rank, module) in order.iter().enumerate() {
        let mut files = Vec::new();
        rust_files(&src.join(module), &mut files);
        rust_files(&src.join(format!("{module}.rs")), &mut files);
        assert!(!files.is_empty(), "src/{module}: no such module");
        for file in files {
            for name in imports(&std::fs::read_to_string(&file).unwrap()) {
                match order.iter().position(|m| *m == name) {
                    Some(r) if r <= rank => {}
                    Some(_) => breaches.push(format!("{}: imports crate::{name}, after {module}", file.display())),
                    None => breaches.push(format!("{}: imports crate::{name}, which the order does not list", file.display())),
                }
            }
        }
    }
    assert!(breaches.is_empty(), "imports against ARCHITECTURE.md's order:\n{}", breaches.join("\n"));
}

#[test]
fn the_check_sees_an_import_against_the_order() {
    assert_eq!(imports("use crate::pipeline::Engine;\nfn f() { crate::kernel_params! {} }"), ["pipeline", "gpu"]);
    assert!(imports("use crate::gpu::Gpu;\n#[cfg(test)]\nmod tests {\n    use crate::bench::x;\n}\n") == ["gpu"]);
}
