//! The flight loop's claim on the CPU. The loop streams setpoints (20 Hz) and heartbeats
//! and must never wait on compute; the threads that compute or write (the planners, the
//! recorder, model checks) run at a lower priority, so on a busy CPU (a Pi fusing and
//! planning at once, a CI machine running the simulator beside us) it is they that wait.

/// The loop's nice level where the OS lets the program set it (root, CAP_SYS_NICE, or
/// the unit's `Nice=`, which sets it before the program starts): ahead of the other
/// processes sharing the CPU (a camera bridge, mavlink-router, in SITL the simulator), so
/// that a busy CPU delays them rather than the setpoints. Not a real-time policy: the
/// loop also fuses frames, and a real-time thread that computes starves the machine.
pub const LOOP_NICE: i32 = -5;

/// Raises the calling thread (the loop, before it starts any other) to [`LOOP_NICE`]
/// where permitted; threads started after inherit it, and workers lower themselves
/// from there. Without permission the loop runs on where it is, logged once.
pub fn raise_loop() {
    #[cfg(target_os = "linux")]
    {
        use rustix::process::{getpriority_process, setpriority_process};
        let Ok(now) = getpriority_process(None) else {
            return;
        };
        if now <= LOOP_NICE {
            return;
        }
        match setpriority_process(None, LOOP_NICE) {
            Ok(()) => log::info!("flight loop at nice {LOOP_NICE}"),
            Err(e) => log::info!(
                "flight loop stays at nice {now} ({e}): the unit's Nice=-5 or CAP_SYS_NICE raises it"
            ),
        }
    }
}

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

    #[test]
    fn the_loop_is_raised_where_permitted_and_its_workers_lowered_from_there() {
        let before = getpriority_process(None).unwrap();
        let (raised, worker) = std::thread::spawn(|| {
            raise_loop();
            let raised = getpriority_process(None).unwrap();
            let worker = std::thread::spawn(|| {
                lower_this_thread("test");
                getpriority_process(None).unwrap()
            })
            .join()
            .unwrap();
            (raised, worker)
        })
        .join()
        .unwrap();
        // Unprivileged, a thread may not lower its nice value: it stays where it was.
        assert!(
            raised == before.min(LOOP_NICE) || raised == before,
            "{raised}"
        );
        if rustix::process::getuid().is_root() {
            assert_eq!(raised, before.min(LOOP_NICE));
        }
        assert_eq!(worker, (raised + WORKER_NICENESS).min(19));
    }
}
