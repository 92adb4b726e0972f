//! The durable job queue: jobs live in the store ([`crate::store::Store::claim_job`] and
//! friends), a [`WorkerPool`] claims and runs them, [`runner`] turns one claimed job into a
//! result or a classified failure, [`backoff`] waits out storage trouble.

pub mod backoff;
pub mod runner;
mod worker;

pub use runner::JobError;
pub use worker::{PoolOptions, WorkerPool};
