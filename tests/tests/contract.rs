//! The wire contract for other languages (`runtime::foreign`): the committed C header and
//! Python module are what the Rust definitions write, and each, compiled or imported by its
//! own language, finds the layout Rust has (sizes, alignments, every field's offset).

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

const REGENERATE: &str = "regenerate with: cargo run --release -p quadsim -- contract --write";

#[test]
fn the_committed_header_and_module_are_what_the_rust_definitions_write() {
    for (rel, text) in [
        ("include/quadsim/contract.h", runtime::foreign::c_header()),
        ("python/quadsim/contract.py", runtime::foreign::python()),
    ] {
        let committed = std::fs::read_to_string(root().join(rel)).unwrap();
        assert!(
            committed == text,
            "{rel} differs from the Rust definitions (a field added, removed or moved, a constant changed): {REGENERATE}"
        );
    }
}

#[test]
fn the_c_header_compiles_as_c_and_cpp_with_rusts_layout() {
    let header = root().join("include/quadsim/contract.h");
    for (compiler, std, lang) in [("cc", "-std=c11", "c"), ("c++", "-std=c++11", "c++")] {
        let out = Command::new(compiler)
            .args([
                std,
                "-Wall",
                "-Wextra",
                "-Werror",
                "-fsyntax-only",
                "-x",
                lang,
            ])
            .arg(&header)
            .output()
            .unwrap_or_else(|e| panic!("cannot run {compiler}: {e}"));
        assert!(
            out.status.success(),
            "{compiler} refused the header: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // The static assertions are the check: a header with one offset off does not compile.
    let wrong = std::fs::read_to_string(&header).unwrap().replace(
        "offsetof(quadsim_VehicleState, velocity) == 64",
        "offsetof(quadsim_VehicleState, velocity) == 72",
    );
    let dir = std::env::temp_dir().join(format!("quadsim-contract-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("contract.h");
    std::fs::write(&bad, wrong).unwrap();
    let out = Command::new("cc")
        .args(["-std=c11", "-fsyntax-only", "-x", "c"])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success(), "a wrong offset must not compile");
    assert!(String::from_utf8_lossy(&out.stderr).contains("quadsim_VehicleState.velocity"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_python_module_imports_with_rusts_layout_and_refuses_another() {
    let module = root().join("python/quadsim/contract.py");
    let out = Command::new("python3").arg(&module).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains(&format!("v{}", shared_types::CONTRACT_VERSION)),
        "{said}"
    );
    // Two fields of VehicleState swapped in the layout: the check names the type and the order.
    let script = format!(
        r#"
import importlib.util, sys
spec = importlib.util.spec_from_file_location("contract", {module:?})
m = importlib.util.module_from_spec(spec)
spec.loader.exec_module(m)
size, align, fields = m.LAYOUT["VehicleState"]
items = list(fields.items())
items[1], items[2] = items[2], items[1]
moved = dict(m.LAYOUT, VehicleState=(size, align, dict(items)))
try:
    m.check(moved)
except ImportError as e:
    print(e)
    sys.exit(0)
sys.exit("a reordered layout was accepted")
"#
    );
    let out = Command::new("python3")
        .args(["-c", &script])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(said.contains("VehicleState has fields"), "{said}");
}
