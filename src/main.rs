/// mimalloc instead of the system allocator: the stability analysis of ten years of days
/// allocates and frees small strings and vectors by the ten thousand; mimalloc took 40 % off
/// the uncached ten-year report (`cargo bench --bench stability_store`: 55 → 32 ms).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    dgcal::cli::run()
}
