//! `fulcrum`: the command line (`cli`).

fn main() -> std::process::ExitCode {
    cli::main()
}
