//! Faults injected on purpose (`--inject KIND:NODE@PERIOD[:ARG]`, scenario key `faults.inject`), and what
//! the run saw of them (`docs/faults.md`).
//!
//! Each stage that has something to do with an injection gets a [`StageFaults`], built before the run:
//! its own injections sorted by period (a cursor walks them against the period counter), the frames to
//! drop on its input link, the state of a frozen or bit-flipped counter, and a small log of what it
//! detected. A stage with no fault configured has none (`Option::None`: one branch a period, no
//! allocation, no system call), and nothing of this touches the lockstep contract then.
//!
//! Where each kind acts (a node's *output link* is the one it sends on; its frame of period `P` is the
//! sample `P - depth`):
//!
//! | kind | on | what |
//! |---|---|---|
//! | `stall:NODE@P:DUR` | any node | the node's worker spins `DUR` (at most 1 s) before the node's step in period `P` |
//! | `panic:NODE@P` | any node | the node's step panics in period `P`, inside its worker |
//! | `nan:NODE@P` | encoder, control | the message it sends in `P` carries a NaN (joint 1's angle, joint 1's command) |
//! | `drop:NODE@P` | any node | its frame of period `P` is lost on its output link (the receiver never sees it) |
//! | `duplicate:NODE@P` | any node | its frame of period `P` is sent twice, with the same sequence number |
//! | `freeze:encoder@P[:DUR]` | encoder | joint 1's counter stops counting from the sample of `P` (for `DUR`, else to the end); counts lost meanwhile stay lost |
//! | `bitflip:encoder@P:BIT` | encoder | bit `BIT` of joint 1's counter flips at the sample of `P` (the register keeps counting from the flipped value) |
//! | `kill:NODE@P` | any node | the parent kills (SIGKILL) the worker process that runs the node once that worker has stepped `P` periods (`--isolation process`, real time) |
//! | `hang:NODE@P` | any node | the same with SIGSTOP: the worker process hangs, and the parent's watch finds it (`--isolation process`, real time) |
//!
//! By job, each file using only those below it: [`report`] (what became of each injection, matched after
//! the run), [`in_loop`] (a stage's faults, armed and applied inside the loop), [`corruption`] (what an
//! injection can do to a message), [`grammar`] (`KIND:NODE@PERIOD[:ARG]`, its bounds and its text). The
//! names the stages and the runtime use are re-exported here.

pub mod corruption;
pub mod grammar;
pub mod in_loop;
pub mod report;

pub use corruption::Message;
pub use grammar::{
    FaultKind, InjectError, Injection, RunInjectionError, UnknownKind, MAX_FREEZE_NS,
    MAX_INJECTIONS, MAX_STALL_NS,
};
pub use in_loop::{Alarms, Armed, Due, Event, Logged, StageFaults, NOTICE_NS};
pub use report::{first_safe_state, InjectedReport, Observed, PanicReport};
