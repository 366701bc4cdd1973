//! The simulation thread: steps the twin, applies stamped setpoints at their step, paces sim
//! time to wall time, and hands samples to the ROS side without ever waiting for it.

use std::collections::HashSet;
use std::mem::Discriminant;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError};
use tokio::sync::oneshot;
use twin::{DaqSample, Scene, StabilityWarning, Twin, TwinState};

use super::setpoints::{Setpoint, SetpointKind, SetpointQueue};
use super::Pace;

/// The answer to a pause / resume / reset request.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply {
    pub success: bool,
    pub message: String,
}

/// From the ROS side to the simulation.
pub enum Command {
    /// A setpoint as received, with its message's wire bytes (CDR) for the log.
    Setpoint(Setpoint, Vec<u8>),
    Pause(oneshot::Sender<Reply>),
    Resume(oneshot::Sender<Reply>),
    Reset(oneshot::Sender<Reply>),
    Stop,
}

/// A sample as handed over, with the monotonic clock at the hand-off (for latency benches).
#[derive(Debug, Clone)]
pub struct Handoff {
    pub sample: DaqSample,
    pub handed_monotonic_ns: i64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Info,
    Warn,
}

/// Health figures over the last report period.
#[derive(Debug, Clone, PartialEq)]
pub struct Stats {
    pub time_s: f64,
    pub real_time_factor: f64,
    pub particle_steps_per_s: f64,
    /// Setpoints received so far (accepted or not): a controller's handshake.
    pub received: u64,
    pub refused: u64,
    pub last_refusal: Option<String>,
    pub dropped_samples: u64,
    pub warnings: Vec<String>,
    pub paused: bool,
}

/// From the simulation to the ROS side; rare, so never dropped (unbounded channel).
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    Log(Level, String),
    Stats(Stats),
    /// A setpoint received, for the log: its wire bytes at the sim time it takes effect
    /// (accepted) or at the sim time it was refused.
    SetpointLogged {
        kind: SetpointKind,
        wire: Vec<u8>,
        time_s: f64,
    },
    /// The run is over (duration reached or stopped); no sample follows.
    Finished {
        time_s: f64,
        wall_s: f64,
        particle_steps_per_s: f64,
    },
}

/// Samples that queue while the ROS side is busy; past this they are dropped and counted.
pub const HANDOFF_CAPACITY: usize = 4096;
const STATS_PERIOD: Duration = Duration::from_secs(1);
/// Falling this far behind wall time restarts pacing instead of rushing to catch up.
const MAX_LAG: Duration = Duration::from_millis(100);

pub struct SimConfig {
    pub scene: Scene,
    pub pace: Pace,
    pub duration_s: Option<f64>,
    pub start_paused: bool,
}

pub struct Channels {
    pub commands: Receiver<Command>,
    pub samples: Sender<Handoff>,
    pub events: Sender<Event>,
}

pub fn monotonic_ns() -> i64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    t.tv_sec * 1_000_000_000 + t.tv_nsec
}

struct Sim {
    config: SimConfig,
    initial: TwinState,
    twin: Twin,
    io: Channels,
    queue: SetpointQueue,
    paused: bool,
    stop: bool,
    /// Pacing anchor: wall instant and sim time that correspond.
    anchor: (Instant, f64),
    received: u64,
    refused: u64,
    last_refusal: Option<String>,
    dropped: u64,
    window: (Instant, f64, u64),
    reported: HashSet<Discriminant<StabilityWarning>>,
    run_started: Instant,
    run_steps: u64,
    run_busy_s: f64,
}

/// Runs until stopped or the duration is reached; the twin is already built.
pub fn run(config: SimConfig, twin: Twin, io: Channels) {
    let now = Instant::now();
    let paused = config.start_paused;
    let mut sim = Sim {
        initial: twin.state(),
        anchor: (now, twin.time_s()),
        window: (now, twin.time_s(), twin.step_count()),
        config,
        twin,
        io,
        queue: SetpointQueue::default(),
        paused,
        stop: false,
        received: 0,
        refused: 0,
        last_refusal: None,
        dropped: 0,
        reported: HashSet::new(),
        run_started: now,
        run_steps: 0,
        run_busy_s: 0.0,
    };
    // Step inside the twin's own pool: its stages then run in place, with no hand-over
    // between threads at every step.
    let pool = sim.twin.thread_pool();
    pool.install(|| sim.main_loop());
    let wall_s = sim.run_started.elapsed().as_secs_f64();
    let particle_steps_per_s =
        sim.run_steps as f64 * sim.twin.particle_count() as f64 / sim.run_busy_s.max(1e-9);
    let _ = sim.io.events.send(Event::Finished {
        time_s: sim.twin.time_s(),
        wall_s,
        particle_steps_per_s,
    });
}

impl Sim {
    fn main_loop(&mut self) {
        let mut last_stats = Instant::now();
        while !self.stop {
            if self.paused {
                let wait = STATS_PERIOD.saturating_sub(last_stats.elapsed());
                match self.io.commands.recv_timeout(wait) {
                    Ok(c) => self.handle(c),
                    Err(RecvTimeoutError::Timeout) => {}
                    Err(RecvTimeoutError::Disconnected) => return,
                }
                if last_stats.elapsed() >= STATS_PERIOD {
                    last_stats = Instant::now();
                    self.report();
                }
                continue;
            }
            while let Ok(c) = self.io.commands.try_recv() {
                self.handle(c);
            }
            if self.stop || self.paused {
                continue;
            }
            if let Some(d) = self.config.duration_s {
                let ran_s = self.twin.time_s() - self.initial_time_s();
                if ran_s >= d - 0.5 * self.twin.step_s() {
                    return;
                }
            }
            self.apply_due();
            let busy = Instant::now();
            let sample = self.twin.step();
            self.run_busy_s += busy.elapsed().as_secs_f64();
            self.run_steps += 1;
            if let Some(sample) = sample {
                self.hand_over(sample);
                self.pace();
            }
            if last_stats.elapsed() >= STATS_PERIOD {
                last_stats = Instant::now();
                self.report();
            }
        }
    }

    fn hand_over(&mut self, sample: DaqSample) {
        let handoff = Handoff {
            sample,
            handed_monotonic_ns: monotonic_ns(),
        };
        match self.io.samples.try_send(handoff) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => self.dropped += 1,
            // The ROS side is gone: nobody to publish to, so stop.
            Err(TrySendError::Disconnected(_)) => self.stop = true,
        }
    }

    /// Realtime: waits (still answering commands) while sim time runs ahead of wall time.
    fn pace(&mut self) {
        if self.config.pace != Pace::Realtime {
            return;
        }
        loop {
            let sim_ahead = self.twin.time_s() - self.anchor.1;
            let target = self.anchor.0 + Duration::from_secs_f64(sim_ahead.max(0.0));
            let now = Instant::now();
            if now >= target {
                if now - target > MAX_LAG {
                    self.anchor = (now, self.twin.time_s());
                }
                return;
            }
            match self.io.commands.recv_timeout(target - now) {
                Ok(c) => {
                    self.handle(c);
                    if self.stop || self.paused {
                        return;
                    }
                }
                Err(RecvTimeoutError::Timeout) => return,
                Err(RecvTimeoutError::Disconnected) => {
                    self.stop = true;
                    return;
                }
            }
        }
    }

    fn handle(&mut self, command: Command) {
        match command {
            Command::Setpoint(s, wire) => self.receive_setpoint(s, wire),
            Command::Pause(reply) => {
                let r = if self.paused {
                    Reply {
                        success: false,
                        message: "already paused".into(),
                    }
                } else {
                    self.paused = true;
                    self.log(
                        Level::Info,
                        format!("paused at sim time {:.6} s", self.twin.time_s()),
                    );
                    Reply {
                        success: true,
                        message: format!("paused at sim time {:.6} s", self.twin.time_s()),
                    }
                };
                let _ = reply.send(r);
            }
            Command::Resume(reply) => {
                let r = if self.paused {
                    self.paused = false;
                    self.restart_clocks();
                    self.log(
                        Level::Info,
                        format!("resumed at sim time {:.6} s", self.twin.time_s()),
                    );
                    Reply {
                        success: true,
                        message: format!("resumed at sim time {:.6} s", self.twin.time_s()),
                    }
                } else {
                    Reply {
                        success: false,
                        message: "not paused".into(),
                    }
                };
                let _ = reply.send(r);
            }
            Command::Reset(reply) => {
                let r = match Twin::from_state(&self.config.scene, &self.initial) {
                    Ok(mut twin) => {
                        twin.use_thread_pool(self.twin.thread_pool());
                        self.twin = twin;
                        self.queue.clear();
                        self.reported.clear();
                        self.restart_clocks();
                        self.log(
                            Level::Info,
                            "reset to the scene's initial state (sim time 0)".into(),
                        );
                        Reply {
                            success: true,
                            message: format!(
                                "reset to the initial state at sim time {:.6} s",
                                self.twin.time_s()
                            ),
                        }
                    }
                    Err(e) => Reply {
                        success: false,
                        message: format!("reset failed: {e}"),
                    },
                };
                let _ = reply.send(r);
            }
            Command::Stop => self.stop = true,
        }
    }

    /// Sim time at the start (0, or a checkpoint's).
    fn initial_time_s(&self) -> f64 {
        self.initial.steps as f64 * self.twin.step_s()
    }

    fn restart_clocks(&mut self) {
        let now = Instant::now();
        self.anchor = (now, self.twin.time_s());
        self.window = (now, self.twin.time_s(), self.twin.step_count());
    }

    fn receive_setpoint(&mut self, s: Setpoint, wire: Vec<u8>) {
        self.received += 1;
        let step_s = self.twin.step_s();
        let time_s = if let Some(reason) = s.refusal() {
            self.refuse(reason);
            self.twin.time_s()
        } else {
            // A stamp already past takes effect at the next step.
            let due = s.due_step(step_s).max(self.twin.step_count());
            self.queue.push(due, s);
            due as f64 * step_s
        };
        let _ = self.io.events.send(Event::SetpointLogged {
            kind: s.kind,
            wire,
            time_s,
        });
    }

    fn apply_due(&mut self) {
        for s in self.queue.take_due(self.twin.step_count()) {
            let result = match s.kind {
                SetpointKind::Speed => self.twin.set_speed(s.value),
                SetpointKind::Load => self.twin.set_load(s.value),
            };
            if let Err(e) = result {
                self.refuse(e.to_string());
            }
        }
    }

    fn refuse(&mut self, reason: String) {
        self.refused += 1;
        self.log(Level::Warn, format!("refused setpoint: {reason}"));
        self.last_refusal = Some(reason);
    }

    fn log(&self, level: Level, text: String) {
        let _ = self.io.events.send(Event::Log(level, text));
    }

    fn report(&mut self) {
        let (since, sim0, steps0) = self.window;
        let wall_s = since.elapsed().as_secs_f64().max(1e-9);
        let particles = self.twin.particle_count() as f64;
        let warnings = self.twin.warnings();
        let kinds: HashSet<_> = warnings.iter().map(std::mem::discriminant).collect();
        for w in &warnings {
            if !self.reported.contains(&std::mem::discriminant(w)) {
                self.log(Level::Warn, format!("stability: {w}"));
            }
        }
        self.reported = kinds;
        let stats = Stats {
            time_s: self.twin.time_s(),
            real_time_factor: (self.twin.time_s() - sim0) / wall_s,
            particle_steps_per_s: (self.twin.step_count() - steps0) as f64 * particles / wall_s,
            received: self.received,
            refused: self.refused,
            last_refusal: self.last_refusal.clone(),
            dropped_samples: self.dropped,
            warnings: warnings.iter().map(|w| w.to_string()).collect(),
            paused: self.paused,
        };
        self.window = (Instant::now(), self.twin.time_s(), self.twin.step_count());
        let _ = self.io.events.send(Event::Stats(stats));
    }
}
