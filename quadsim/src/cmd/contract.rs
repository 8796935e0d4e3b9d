//! Prints or writes the wire contract for other languages (`runtime::foreign`): the C header
//! and the Python module, from the Rust definitions.

use clap::ValueEnum;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Language {
    /// include/quadsim/contract.h
    C,
    /// python/quadsim/contract.py
    Python,
    /// the layout and the constants as JSON
    Json,
}

/// The quadsim wire contract for C, C++ and Python, written from the Rust definitions.
#[derive(Debug, clap::Args)]
pub struct Cli {
    /// Print this language's file to standard output.
    #[arg(value_enum)]
    language: Option<Language>,
    /// Write the C header and the Python module into the checkout at ROOT (default: this
    /// source tree): include/quadsim/contract.h and python/quadsim/contract.py.
    #[arg(long, conflicts_with = "language")]
    write: bool,
    /// The checkout to write into.
    #[arg(long, value_name = "ROOT", requires = "write")]
    root: Option<PathBuf>,
}

/// Where each file lives in a checkout.
const C_PATH: &str = "include/quadsim/contract.h";
const PYTHON_PATH: &str = "python/quadsim/contract.py";

fn write(root: &Path, rel: &str, text: &str) -> std::io::Result<()> {
    let path = root.join(rel);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(&path, text)?;
    eprintln!("quadsim contract: wrote {}", path.display());
    Ok(())
}

/// `quadsim contract`: exit status 0, 1 (a file not written) or 2 (nothing asked).
pub fn main(cli: Cli) -> ExitCode {
    if cli.write {
        let root = cli
            .root
            .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join(".."));
        for (rel, text) in [
            (C_PATH, runtime::foreign::c_header()),
            (PYTHON_PATH, runtime::foreign::python()),
        ] {
            if let Err(e) = write(&root, rel, &text) {
                eprintln!(
                    "quadsim contract: cannot write {}: {e}",
                    root.join(rel).display()
                );
                return ExitCode::FAILURE;
            }
        }
        return ExitCode::SUCCESS;
    }
    let Some(language) = cli.language else {
        eprintln!(
            "quadsim contract: name a language (c, python, json) or give --write; see --help"
        );
        return ExitCode::from(2);
    };
    let text = match language {
        Language::C => runtime::foreign::c_header(),
        Language::Python => runtime::foreign::python(),
        Language::Json => runtime::foreign::json(),
    };
    print!("{text}");
    ExitCode::SUCCESS
}
