//! quadsim's front door: the `quadsim` command's subcommands as a library. `run` starts and
//! supervises a multi-process run ([`launch`]); the others ([`cmd`]) are the offline tools.

pub mod cmd;
pub mod launch;
pub mod replay;
pub mod summary;

/// Prints `quadsim <sub>: error: ...` (with the error's sources) and gives exit status 1; an
/// `Ok` status passes through.
pub fn report_error(sub: &str, result: anyhow::Result<i32>) -> i32 {
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!(
                "quadsim {sub}: error: {}",
                runtime::cli::error_text(e.as_ref())
            );
            1
        }
    }
}
