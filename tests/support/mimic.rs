//! For the test binaries with a harness of their own (libtest-mimic): a test body as a trial.

use libtest_mimic::Failed;

/// One test on a runtime of its own, as `#[tokio::test(flavor = "multi_thread", worker_threads = 2)]`
/// gives; a panic fails it.
pub fn run(body: impl Future<Output = ()>) -> Result<(), Failed> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| rt.block_on(body))).map_err(|p| {
        let message = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        Failed::from(message)
    })
}
