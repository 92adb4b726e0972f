/// mimalloc instead of the system allocator: the stability analysis of ten years of days
/// allocates and frees small strings and vectors by the ten thousand, and glibc's malloc made
/// the uncached report 40 % slower (`cargo bench --bench stability_store`).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    dgcal::cli::run()
}
