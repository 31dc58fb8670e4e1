//! `cbfly-fw`: the cbfly firmware on the host (SITL). See [`cbfly_runtime::cli`].

fn main() -> std::process::ExitCode {
    cbfly_runtime::cli::main(std::env::args().skip(1))
}
