//! Steps the simulation on a thread of its own, so that a step slower than a
//! frame (100k SPH particles take 20–35 ms) never holds up the window.
//!
//! The worker owns the simulation that advances. After each job it sends back
//! a copy ([`Simulation`] is `Clone`), which becomes the picture the window
//! draws and the state its widgets read. Mouse tools and live edits apply at
//! once to that copy, for immediate feedback, and are queued as
//! [`Command`]s: they go to the worker with the next job, and are applied
//! again to each copy that comes back from a job dispatched before them. A
//! restart (reset, load, rebuilding edit, single step) hands the worker a
//! fresh copy under a new epoch, and results of older epochs are dropped.
//!
//! Up to [`DEPTH`] jobs are out at once, so that the next one is already
//! queued when the worker finishes one: the window dispatches only when it
//! draws a frame, and with a single job out the worker waited for that frame
//! after every job.

use super::state::{Command, FrameReport, MAX_FRAME_DT, run_steps};
use flot::scene::RunParams;
use flot::{SimError, Simulation};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::thread::JoinHandle;
use web_time::Instant;

/// Wall-clock time one job may step (s), unless the window's frames are
/// further apart: it bounds how late a mouse tool or an edit reaches the
/// advancing simulation. A job gets at least the interval since the previous
/// one, or a window capped at 20 FPS (one dispatch a frame) would leave the
/// worker idle a third of the time.
const WORKER_BUDGET: f64 = 1.0 / 30.0;

/// Most jobs out at once. With one, the worker idled from the end of each job
/// to the window's next frame: under Xvfb on two cores, the default dam break
/// took 872 steps/s uncapped and 402 at a 30 FPS cap, against 1 266 headless
/// (one solver thread, 2026-12-25).
const DEPTH: u32 = 2;

/// A job for the worker.
enum Job {
    /// Continue from this state.
    Restart(u64, Box<Simulation>),
    /// Apply `commands`, then step toward `wanted` more seconds, at most
    /// `substeps` steps and `budget` seconds of stepping; job number `seq`.
    Advance {
        seq: u64,
        commands: Vec<Command>,
        wanted: f64,
        substeps: u32,
        budget: f64,
    },
}

/// What one job achieved.
pub struct Done {
    epoch: u64,
    /// The job's number (see [`Stepper::dispatch`]).
    pub seq: u64,
    /// A copy of the simulation after the job.
    pub sim: Box<Simulation>,
    /// The first error of the job's steps, if any.
    pub result: Result<(), SimError>,
    /// The job's steps and timings.
    pub report: FrameReport,
}

/// The worker thread and its two queues.
pub struct Stepper {
    jobs: Option<Sender<Job>>,
    done: Receiver<Done>,
    thread: Option<JoinHandle<()>>,
    epoch: u64,
    /// The last job's number.
    seq: u64,
    /// Jobs out, of this epoch.
    in_flight: u32,
    last_dispatch: Option<Instant>,
}

impl Stepper {
    /// Starts a worker on a copy of `sim`.
    pub fn new(sim: &Simulation) -> Self {
        let (jobs, inbox) = channel();
        let (outbox, done) = channel();
        let start = Box::new(sim.clone());
        let thread = std::thread::Builder::new()
            .name("flot-stepper".into())
            .spawn(move || work(*start, inbox, outbox))
            .expect("the system can start a thread");
        Stepper {
            jobs: Some(jobs),
            done,
            thread: Some(thread),
            epoch: 0,
            seq: 0,
            in_flight: 0,
            last_dispatch: None,
        }
    }

    /// Whether a job is out.
    #[cfg(test)]
    pub fn busy(&self) -> bool {
        self.in_flight > 0
    }

    /// Whether another job can go out now.
    pub fn ready(&self) -> bool {
        self.in_flight < DEPTH
    }

    /// Whether the worker has stopped (only a panic in a solver stops it
    /// while the window lives).
    pub fn stopped(&self) -> bool {
        self.thread.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// Makes the worker continue from a copy of `sim`; a job still out is
    /// dropped when it returns.
    pub fn restart(&mut self, sim: &Simulation) {
        self.epoch += 1;
        self.in_flight = 0;
        self.last_dispatch = None;
        self.send(Job::Restart(self.epoch, Box::new(sim.clone())));
    }

    /// Sends a job: `commands`, then stepping toward the simulated time that
    /// the time scale × the wall time since the last job asks for (`first`
    /// seconds for the first job after a start or a pause, at most
    /// `MAX_FRAME_DT`), in at most `run.substeps` steps and `WORKER_BUDGET`
    /// or that wall time, whichever is longer, of stepping. Returns the job's
    /// number, which its [`Done`] carries: increasing, so a result says which
    /// commands it has seen.
    pub fn dispatch(&mut self, commands: Vec<Command>, run: RunParams, first: f64) -> u64 {
        let now = Instant::now();
        let wall = self
            .last_dispatch
            .map_or(first, |t| now.duration_since(t).as_secs_f64())
            .clamp(0.0, MAX_FRAME_DT);
        self.last_dispatch = Some(now);
        self.in_flight += 1;
        self.seq += 1;
        self.send(Job::Advance {
            seq: self.seq,
            commands,
            wanted: f64::from(run.time_scale) * wall,
            substeps: run.substeps,
            budget: WORKER_BUDGET.max(wall),
        });
        self.seq
    }

    /// Forgets when the last job left, so a pause is not caught up with.
    pub fn pause(&mut self) {
        self.last_dispatch = None;
    }

    /// The result of the oldest job out, if it has come back.
    pub fn poll(&mut self) -> Option<Done> {
        while let Ok(done) = self.done.try_recv() {
            if let Some(d) = self.accept(done) {
                return Some(d);
            }
        }
        None
    }

    /// Waits for the oldest job out, if any, and returns its result.
    pub fn wait(&mut self) -> Option<Done> {
        while self.in_flight > 0 {
            let Ok(done) = self.done.recv() else {
                self.in_flight = 0;
                return None;
            };
            if let Some(d) = self.accept(done) {
                return Some(d);
            }
        }
        None
    }

    fn accept(&mut self, done: Done) -> Option<Done> {
        (done.epoch == self.epoch).then(|| {
            self.in_flight -= 1;
            done
        })
    }

    fn send(&mut self, job: Job) {
        // A stopped worker drops the job; the window sees `stopped()`.
        if let Some(j) = &self.jobs
            && j.send(job).is_err()
        {
            self.in_flight = 0;
        }
    }
}

impl Drop for Stepper {
    fn drop(&mut self) {
        // Closing the queue ends the worker's loop after its current job.
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The worker's loop: one job at a time, in order, until the queue closes.
fn work(mut sim: Simulation, jobs: Receiver<Job>, done: Sender<Done>) {
    let mut epoch = 0;
    for job in jobs {
        match job {
            Job::Restart(e, s) => {
                epoch = e;
                sim = *s;
            }
            Job::Advance {
                seq,
                commands,
                wanted,
                substeps,
                budget,
            } => {
                for c in &commands {
                    // Errors were shown when the window applied the command.
                    let _ = c.apply(&mut sim);
                }
                let (result, report) = run_steps(&mut sim, wanted, substeps, budget);
                let copy = Box::new(sim.clone());
                if done
                    .send(Done {
                        epoch,
                        seq,
                        sim: copy,
                        result,
                        report,
                    })
                    .is_err()
                {
                    return;
                }
            }
        }
    }
}
