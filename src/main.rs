fn main() -> std::process::ExitCode {
    dgcal::cli::run()
}
