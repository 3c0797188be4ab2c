//! Which CPUs a thread runs on: the pipeline's main threads, the workers, the thread pools.

use crate::ServiceError;

/// The CPUs this process may run on.
pub fn allowed_cpus() -> Vec<usize> {
    use nix::sched::{sched_getaffinity, CpuSet};
    use nix::unistd::Pid;
    match sched_getaffinity(Pid::from_raw(0)) {
        Ok(set) => (0..CpuSet::count())
            .filter(|&c| set.is_set(c).unwrap_or(false))
            .collect(),
        Err(_) => Vec::new(),
    }
}

/// A thread pool builder: with `pin`, thread k runs on the k-th CPU this process may use (a
/// thread that cannot be pinned runs unpinned). The number of threads is rayon's default.
pub fn pool_builder(pin: bool) -> rayon::ThreadPoolBuilder {
    let builder = rayon::ThreadPoolBuilder::new();
    let cpus = allowed_cpus();
    if !pin || cpus.is_empty() {
        return builder;
    }
    builder.start_handler(move |k| {
        let _ = pin_main_thread(cpus[k % cpus.len()]);
    })
}

/// Run the calling thread on CPU `cpu` only. Threads it starts afterwards inherit that; threads
/// started before keep theirs.
///
/// The world, the estimator and the coordinator take turns: each waits while another computes.
/// With all three on one CPU, each hand-off is a switch on that CPU instead of waking an idle
/// one, which is cheaper on a virtual machine (`fimrh bench runtime` measures both).
pub fn pin_main_thread(cpu: usize) -> Result<(), ServiceError> {
    use nix::sched::{sched_setaffinity, CpuSet};
    use nix::unistd::Pid;
    let mut set = CpuSet::new();
    set.set(cpu)
        .and_then(|()| sched_setaffinity(Pid::from_raw(0), &set))
        .map_err(|cause| ServiceError::Affinity { cpu, cause })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pinned pool runs thread k on the k-th allowed CPU only; an unpinned one leaves every
    /// thread on every CPU.
    #[test]
    fn a_pinned_pool_runs_one_thread_per_cpu() {
        let all = allowed_cpus();
        let pool = pool_builder(true)
            .num_threads(2 * all.len())
            .build()
            .expect("pool");
        let cpus = pool.broadcast(|c| (c.index(), allowed_cpus()));
        assert_eq!(cpus.len(), 2 * all.len());
        for (k, cpus) in cpus {
            assert_eq!(cpus, [all[k % all.len()]], "thread {k}");
        }
        let pool = pool_builder(false).num_threads(2).build().expect("pool");
        for cpus in pool.broadcast(|_| allowed_cpus()) {
            assert_eq!(cpus, all);
        }
    }
}
