//! The `bel` command line: one subcommand per job over the library API.

mod cli;

use std::process::ExitCode;

use clap::Parser;

/// mimalloc instead of glibc's malloc: reading and compiling a network of 200,000 variables
/// makes millions of small allocations, and glibc's malloc and free were a third of its
/// instructions (callgrind on a 20,000-variable chain).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    // Mesa's device-select Vulkan layer connects to Wayland to order the devices, and on a
    // headless machine libwayland prints "XDG_RUNTIME_DIR is invalid" to stderr at every run;
    // bel chooses its adapter itself, so the layer is turned off unless the user set it.
    if std::env::var_os("NODEVICE_SELECT").is_none() {
        // SAFETY: the first statement of main, before any other thread exists.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bel: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
