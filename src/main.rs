//! The `qilc` command line: a thin layer over the library (every study is a
//! [`Scenario`](qilc::scenario::Scenario); nothing here the library lacks). The commands live
//! in [`cli`].

mod cli;

/// Run the command line; see [`cli::main`].
fn main() -> std::process::ExitCode {
    cli::main()
}
