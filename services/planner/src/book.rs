//! The coordinator's book of one search over the pool: which subtree jobs wait to be dealt,
//! which worker holds which, which are answered, which were dealt again for a slow worker, and
//! which a deadline left unsearched. It does no IPC and reads no clock: the coordinator tells
//! it what happened and when (`now`), and sends what it deals.

use crate::JOBS_IN_FLIGHT;
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// A job in flight for longer than this (and than [`SLOW_FACTOR`] times the longest answered
/// one of the search) is dealt again once nothing else is left to deal.
pub(crate) const SLOW_AFTER: Duration = Duration::from_millis(50);
/// See [`SLOW_AFTER`].
pub(crate) const SLOW_FACTOR: u32 = 8;

/// One worker's place in the book.
#[derive(Debug, Clone, Default, PartialEq)]
struct Seat {
    /// Its process is alive (the coordinator's last look).
    alive: bool,
    /// It sat on a job far longer than the others took: it gets no new job until it answers.
    slow: bool,
    /// Jobs dealt to it and not answered (by anyone), in the order dealt.
    in_flight: Vec<usize>,
}

impl Seat {
    fn answering(&self) -> bool {
        self.alive && !self.slow
    }
}

/// What an answer to a job was.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Answer {
    /// The first answer to the job: it counts.
    First,
    /// The job was answered before (it had been dealt twice), or abandoned at the deadline.
    Again,
    /// No such job or no such worker.
    Unknown,
}

/// Jobs dealt again because their worker was slow ([`JobBook::deal_late_again`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Late {
    /// The worker.
    pub worker: usize,
    /// How many of its jobs were dealt again.
    pub jobs: usize,
    /// It was not slow before.
    pub newly_slow: bool,
}

/// The book of one search of `jobs` subtrees (see the module).
#[derive(Debug, Clone)]
pub(crate) struct JobBook {
    seats: Vec<Seat>,
    /// Jobs to deal, front first.
    pending: VecDeque<usize>,
    done: Vec<bool>,
    /// When each job was first dealt.
    dealt: Vec<Option<Instant>>,
    /// Dealt again for a slow worker (at most once).
    copied: Vec<bool>,
    /// The longest time a job took from its first deal to its answer.
    longest: Duration,
    /// Left unsearched at the deadline.
    abandoned: Vec<usize>,
}

impl JobBook {
    /// A search of `jobs` jobs, all waiting, over workers of which `alive[k]` is alive and
    /// `slow[k]` was slow in the search before (it stays so until it answers).
    pub fn new(jobs: usize, alive: &[bool], slow: &[bool]) -> Self {
        Self {
            seats: alive
                .iter()
                .zip(slow)
                .map(|(&alive, &slow)| Seat {
                    alive,
                    slow,
                    in_flight: Vec::new(),
                })
                .collect(),
            pending: (0..jobs).collect(),
            done: vec![false; jobs],
            dealt: vec![None; jobs],
            copied: vec![false; jobs],
            longest: Duration::ZERO,
            abandoned: Vec::new(),
        }
    }

    /// Jobs waiting to be dealt.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Every job is answered or abandoned.
    pub fn all_done(&self) -> bool {
        self.done.iter().all(|&d| d)
    }

    /// Job `id` is answered or abandoned.
    pub fn is_done(&self, id: usize) -> bool {
        self.done.get(id).copied().unwrap_or(false)
    }

    /// Worker `k` was slow when last heard of (for the next search's book).
    pub fn slow(&self, k: usize) -> bool {
        self.seats.get(k).is_some_and(|s| s.slow)
    }

    /// Jobs that wait and no worker that answers: the coordinator must search them itself.
    pub fn stranded(&self) -> bool {
        !self.pending.is_empty() && !self.seats.iter().any(Seat::answering)
    }

    /// Worker `k`'s process changed (died; or a new one took its place, `alive`): the jobs it
    /// held go back to the front of the queue in the order they were dealt, and a new process
    /// has not been slow yet. Returns how many jobs it held.
    pub fn replaced(&mut self, k: usize, alive: bool) -> usize {
        let Some(seat) = self.seats.get_mut(k) else {
            return 0;
        };
        let held = seat.in_flight.len();
        for id in seat.in_flight.drain(..).rev() {
            if !self.pending.contains(&id) {
                self.pending.push_front(id);
            }
        }
        seat.alive = alive;
        seat.slow = false;
        held
    }

    /// The next job for worker `k`, if it answers, holds fewer than [`JOBS_IN_FLIGHT`] and one
    /// waits; it is recorded as dealt to `k` at `now`.
    pub fn deal(&mut self, k: usize, now: Instant) -> Option<usize> {
        let seat = self.seats.get_mut(k)?;
        if !seat.answering() || seat.in_flight.len() >= JOBS_IN_FLIGHT {
            return None;
        }
        let id = self.pending.pop_front()?;
        seat.in_flight.push(id);
        self.dealt[id].get_or_insert(now);
        Some(id)
    }

    /// The next waiting job, for the coordinator to search itself; it is done once taken.
    pub fn take(&mut self) -> Option<usize> {
        let id = self.pending.pop_front()?;
        self.done[id] = true;
        Some(id)
    }

    /// The deadline has passed: nothing waiting is dealt any more; those jobs are abandoned.
    pub fn abandon_pending(&mut self) {
        for id in self.pending.drain(..) {
            if !self.done[id] {
                self.done[id] = true;
                self.abandoned.push(id);
            }
        }
    }

    /// The jobs left unsearched at the deadline.
    pub fn abandoned(&self) -> &[usize] {
        &self.abandoned
    }

    /// Once nothing waits: every job held for longer than [`SLOW_AFTER`] and [`SLOW_FACTOR`]
    /// times the longest answered one, and not dealt again before, goes to the back of the queue,
    /// and its worker is slow (it gets no new job until it answers). Returns, per worker that
    /// had such jobs, how many.
    pub fn deal_late_again(&mut self, now: Instant) -> Vec<Late> {
        if !self.pending.is_empty() {
            return Vec::new();
        }
        let limit = self.late_after();
        let mut out = Vec::new();
        for (k, seat) in self.seats.iter_mut().enumerate() {
            let late: Vec<usize> = seat
                .in_flight
                .iter()
                .copied()
                .filter(|&id| {
                    !self.copied[id]
                        && self.dealt[id].is_some_and(|t| now.saturating_duration_since(t) > limit)
                })
                .collect();
            if late.is_empty() {
                continue;
            }
            out.push(Late {
                worker: k,
                jobs: late.len(),
                newly_slow: !seat.slow,
            });
            seat.slow = true;
            for id in late {
                self.copied[id] = true;
                self.pending.push_back(id);
            }
        }
        out
    }

    /// How long a job may be held before it is dealt again ([`JobBook::deal_late_again`]).
    pub fn late_after(&self) -> Duration {
        SLOW_AFTER.max(self.longest * SLOW_FACTOR)
    }

    /// Worker `k` was heard from: a slow worker answers again. Returns true if it was slow.
    pub fn heard(&mut self, k: usize) -> bool {
        match self.seats.get_mut(k) {
            Some(seat) if seat.slow => {
                seat.slow = false;
                true
            }
            _ => false,
        }
    }

    /// Worker `k` answered job `id` at `now`. The first answer counts: the job is done, taken
    /// from the queue and from every worker that holds a copy.
    pub fn answer(&mut self, k: usize, id: usize, now: Instant) -> Answer {
        if id >= self.done.len() || k >= self.seats.len() {
            return Answer::Unknown;
        }
        self.seats[k].in_flight.retain(|&j| j != id);
        if self.done[id] {
            return Answer::Again;
        }
        self.done[id] = true;
        if let Some(t) = self.dealt[id] {
            self.longest = self.longest.max(now.saturating_duration_since(t));
        }
        self.pending.retain(|&j| j != id);
        for seat in &mut self.seats {
            seat.in_flight.retain(|&j| j != id);
        }
        Answer::First
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    /// Deal to every worker in turn until nothing more can be dealt; (worker, job) in order.
    fn deal_all(book: &mut JobBook, now: Instant) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        for k in 0..book.seats.len() {
            while let Some(id) = book.deal(k, now) {
                out.push((k, id));
            }
        }
        out
    }

    #[test]
    fn every_worker_holds_at_most_its_share_and_answers_free_room() {
        let t = Instant::now();
        let mut book = JobBook::new(7, &[true, true, true], &[false; 3]);
        assert_eq!(
            deal_all(&mut book, t),
            [(0, 0), (0, 1), (1, 2), (1, 3), (2, 4), (2, 5)]
        );
        assert_eq!(book.pending(), 1);
        assert_eq!(book.deal(0, t), None, "worker 0 holds JOBS_IN_FLIGHT");
        assert_eq!(book.answer(0, 0, t + ms(5)), Answer::First);
        assert_eq!(book.deal(0, t), Some(6));
        for (k, id) in [(0, 1), (1, 2), (1, 3), (2, 4), (2, 5), (0, 6)] {
            assert!(!book.all_done());
            assert_eq!(book.answer(k, id, t + ms(6)), Answer::First);
        }
        assert!(book.all_done());
        assert!(book.abandoned().is_empty());
    }

    #[test]
    fn a_lost_worker_s_jobs_are_dealt_first_in_their_order() {
        let t = Instant::now();
        let mut book = JobBook::new(6, &[true, true], &[false; 2]);
        deal_all(&mut book, t);
        assert_eq!(book.replaced(0, false), 2);
        assert_eq!(book.deal(0, t), None, "a dead worker gets nothing");
        assert_eq!(book.answer(1, 2, t), Answer::First);
        // Jobs 0 and 1 go before 4 and 5.
        assert_eq!(book.deal(1, t), Some(0));
        assert_eq!(book.answer(1, 3, t), Answer::First);
        assert_eq!(book.deal(1, t), Some(1));
        // A restarted process takes the seat and gets jobs again.
        assert_eq!(book.replaced(0, true), 0);
        assert_eq!(book.deal(0, t), Some(4));
        // The dead process's late answer to job 0 still counts once; the copy's is a repeat.
        assert_eq!(book.answer(0, 0, t), Answer::First);
        assert_eq!(book.answer(1, 0, t), Answer::Again);
        assert_eq!(book.answer(7, 0, t), Answer::Unknown);
        assert_eq!(book.answer(0, 6, t), Answer::Unknown);
    }

    #[test]
    fn a_job_held_too_long_is_dealt_once_more_and_the_first_answer_counts() {
        let t = Instant::now();
        let mut book = JobBook::new(4, &[true, true], &[false; 2]);
        deal_all(&mut book, t);
        // Worker 1 answers its jobs in 10 ms; worker 0 sits on its own.
        assert_eq!(book.answer(1, 2, t + ms(10)), Answer::First);
        assert_eq!(book.answer(1, 3, t + ms(10)), Answer::First);
        assert_eq!(book.late_after(), SLOW_AFTER.max(ms(80)));
        assert!(book.deal_late_again(t + ms(79)).is_empty(), "not late yet");
        let late = book.deal_late_again(t + ms(81));
        assert_eq!(
            late,
            [Late {
                worker: 0,
                jobs: 2,
                newly_slow: true
            }]
        );
        assert!(book.slow(0));
        assert_eq!(book.deal(0, t), None, "a slow worker gets no new job");
        assert_eq!(book.deal(1, t + ms(81)), Some(0));
        assert_eq!(book.deal(1, t + ms(81)), Some(1));
        // Dealt again once only.
        assert!(book.deal_late_again(t + ms(1000)).is_empty());
        assert_eq!(book.answer(1, 0, t + ms(90)), Answer::First);
        // The slow worker answers at last: it answers again, and its copy of job 0 is a repeat.
        assert!(book.heard(0));
        assert!(!book.slow(0));
        assert_eq!(book.answer(0, 0, t + ms(95)), Answer::Again);
        assert_eq!(book.answer(0, 1, t + ms(95)), Answer::First);
        assert_eq!(book.answer(1, 1, t + ms(99)), Answer::Again);
        assert!(book.all_done());
    }

    #[test]
    fn jobs_are_dealt_again_only_once_nothing_waits() {
        let t = Instant::now();
        let mut book = JobBook::new(3, &[true], &[false]);
        deal_all(&mut book, t);
        assert!(
            book.deal_late_again(t + ms(500)).is_empty(),
            "job 2 still waits"
        );
    }

    #[test]
    fn at_the_deadline_what_waits_is_abandoned() {
        let t = Instant::now();
        let mut book = JobBook::new(5, &[true], &[false]);
        deal_all(&mut book, t);
        book.abandon_pending();
        assert_eq!(book.abandoned(), [2, 3, 4]);
        assert_eq!(book.pending(), 0);
        assert!(!book.all_done());
        assert_eq!(book.answer(0, 0, t), Answer::First);
        assert_eq!(book.answer(0, 1, t), Answer::First);
        assert!(book.all_done());
        assert_eq!(book.answer(0, 3, t), Answer::Again);
    }

    #[test]
    fn with_no_worker_answering_the_coordinator_takes_what_waits() {
        let t = Instant::now();
        // Worker 0 is dead, worker 1 was slow in the search before.
        let mut book = JobBook::new(3, &[false, true], &[false, true]);
        assert!(deal_all(&mut book, t).is_empty());
        assert!(book.stranded());
        assert_eq!(book.take(), Some(0));
        assert!(book.is_done(0));
        assert_eq!(book.take(), Some(1));
        assert_eq!(book.take(), Some(2));
        assert_eq!(book.take(), None);
        assert!(!book.stranded());
        assert!(book.all_done());
    }
}
