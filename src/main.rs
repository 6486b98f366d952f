fn main() -> std::process::ExitCode {
    flexarm::cli::main()
}
