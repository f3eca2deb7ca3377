//! The flight loop's claim on the CPU. The loop streams setpoints (20 Hz) and heartbeats
//! and must never wait on compute; the threads that compute or write (the planners, the
//! recorder, model checks) run at a lower priority, so on a busy CPU (a Pi fusing and
//! planning at once, a CI machine running the simulator beside us) it is they that wait.

/// How much nicer a worker is than the loop (Linux nice levels: each is a factor of
/// about 1.25 in CPU weight; 10 gives the loop about nine times a worker's share).
pub const WORKER_NICENESS: i32 = 10;

/// Lowers the calling thread's priority by [`WORKER_NICENESS`], never past the lowest
/// (Linux keeps the nice value per thread, and a process a thread starts inherits it).
/// Where the OS refuses, the worker runs on at the loop's priority, logged.
pub fn lower_this_thread(name: &str) {
    #[cfg(target_os = "linux")]
    {
        use rustix::process::{getpriority_process, setpriority_process};
        let lowered = getpriority_process(None)
            .and_then(|now| setpriority_process(None, (now + WORKER_NICENESS).min(19)));
        if let Err(e) = lowered {
            log::warn!("{name} thread: cannot lower its priority ({e}): it competes with the loop");
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = name;
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use rustix::process::getpriority_process;

    use super::*;

    #[test]
    fn a_worker_is_nicer_than_the_thread_that_started_it_and_the_starter_is_untouched() {
        let before = getpriority_process(None).unwrap();
        let worker = std::thread::spawn(|| {
            lower_this_thread("test");
            getpriority_process(None).unwrap()
        })
        .join()
        .unwrap();
        assert_eq!(worker, (before + WORKER_NICENESS).min(19));
        assert_eq!(
            getpriority_process(None).unwrap(),
            before,
            "per thread, not per process"
        );
    }
}
