//! The account of a run: latency histograms, the cause of every miss, the ledger of every sample, the
//! per-period trace, and the run's report gathered from them.
//!
//! - `metrics`: fixed-bound histograms recorded without allocation, and their summaries;
//! - `causes`: gaps seen by the workers joined with the kernel's counters, a cause per miss;
//! - [`ledger`]: every sample accounted for, board by board and link by link;
//! - `own_work`: each period's work kept for the run, and its spread over the periods no gap overlapped;
//! - [`trace`]: the per-period trace the control stage writes;
//! - [`live`]: the lock-free snapshot the stages store once a period for the live view;
//! - [`seconds`]: the histograms second by second (a lock-free mirror the CLI samples) for `--hlog`;
//! - [`run_report`]: the readable table and the JSON object of `deltaloop run`;
//! - [`process_fault`]: a worker process that died or hung, as the report tells it;
//! - [`remote`]: a worker on another host, its clock's offset estimated.

pub(crate) mod causes;
pub mod ledger;
pub mod live;
pub(crate) mod metrics;
pub(crate) mod own_work;
pub mod process_fault;
pub mod remote;
pub mod run_report;
pub mod seconds;
pub mod trace;
