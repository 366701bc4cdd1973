//! The simulation thread, the node's driver loop: steps the engine one period at a time,
//! applies stamped setpoints before their period ([`SetpointQueue`]), paces sim time to wall
//! time, and hands samples to the ROS side without ever waiting for it. It knows engines only
//! through [`Engine`].

use std::collections::HashSet;
use std::mem::Discriminant;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError};
use tokio::sync::oneshot;
use twin::engine::Cost;
use twin::{
    ConvergenceReport, ConvergenceTotals, DaqSample, Engine, Setpoint, SetpointKind, SetpointQueue,
    StabilityWarning,
};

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
    /// The engine's tier.
    pub tier: &'static str,
    pub time_s: f64,
    pub real_time_factor: f64,
    /// For engines with particles.
    pub particle_steps_per_s: Option<f64>,
    /// Setpoints received so far (accepted or not): a controller's handshake.
    pub received: u64,
    /// Setpoints received after the sim time of their stamp had passed, so applied at the
    /// next period instead: a controller streaming a trace fell behind the twin.
    pub late: u64,
    pub refused: u64,
    pub last_refusal: Option<String>,
    pub dropped_samples: u64,
    pub warnings: Vec<String>,
    pub paused: bool,
    /// Pacing to real time and below [`BEHIND`] x real time over the report period: what
    /// to say (the tier, and the tier that would keep up).
    pub behind: Option<String>,
    /// The contact solver's convergence over the report period, for engines with one.
    pub convergence: Option<ConvergenceReport>,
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
        /// Over the engine's own stepping time, for engines with particles.
        particle_steps_per_s: Option<f64>,
        /// The contact solver's convergence since the engine was last built (the start, a
        /// reset or a tier switch), for engines with one.
        convergence: Option<ConvergenceReport>,
    },
}

/// Samples that queue while the ROS side is busy; past this they are dropped and counted.
pub const HANDOFF_CAPACITY: usize = 4096;
const STATS_PERIOD: Duration = Duration::from_secs(1);
/// Below this real-time factor over a report period a paced run is behind (WARN).
pub const BEHIND: f64 = 0.95;
/// Falling this far behind wall time restarts pacing instead of rushing to catch up.
const MAX_LAG: Duration = Duration::from_millis(100);

pub struct SimConfig {
    pub pace: Pace,
    pub duration_s: Option<f64>,
    pub start_paused: bool,
    /// The engine's tier, and the most accurate tier that holds real time (name, measured
    /// real-time factor) when this one does not, for the "behind" warning.
    pub tier: &'static str,
    pub keeps_up: Option<(String, f64)>,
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
    io: Channels,
    queue: SetpointQueue,
    paused: bool,
    stop: bool,
    /// Sim time at the start (0, or a checkpoint's): the duration counts from it.
    start_time_s: f64,
    /// Pacing anchor: wall instant and sim time that correspond.
    anchor: (Instant, f64),
    received: u64,
    late: u64,
    refused: u64,
    last_refusal: Option<String>,
    dropped: u64,
    /// Report window: wall instant, sim time, cost and solver convergence at its start.
    window: (Instant, f64, Cost, Option<ConvergenceTotals>),
    reported: HashSet<Discriminant<StabilityWarning>>,
    /// Whether the last report period was behind real time (logged when it starts).
    behind: bool,
    run_started: Instant,
    /// The run's cost before the engine's latest (re)start, and the engine's cost then.
    cost_before: Cost,
    stretch_start: Cost,
}

/// Runs until stopped or the duration is reached; the engine is already built.
pub fn run(config: SimConfig, mut engine: Box<dyn Engine>, io: Channels) {
    let now = Instant::now();
    let paused = config.start_paused;
    let mut sim = Sim {
        start_time_s: engine.time_s(),
        anchor: (now, engine.time_s()),
        window: (now, engine.time_s(), engine.cost(), engine.convergence()),
        config,
        io,
        queue: SetpointQueue::default(),
        paused,
        stop: false,
        received: 0,
        late: 0,
        refused: 0,
        last_refusal: None,
        dropped: 0,
        reported: HashSet::new(),
        behind: false,
        run_started: now,
        cost_before: Cost::default(),
        stretch_start: engine.cost(),
    };
    // In the engine's own context (the particle twin's pool): no step pays for a hand-over
    // between threads.
    engine.within(&mut |engine| sim.main_loop(engine));
    // A last report, so a controller's handshake sees every setpoint the run received.
    sim.report(engine.as_ref());
    let wall_s = sim.run_started.elapsed().as_secs_f64();
    let cost = sim.run_cost(engine.as_ref());
    let _ = sim.io.events.send(Event::Finished {
        time_s: engine.time_s(),
        wall_s,
        particle_steps_per_s: cost.particle_steps_per_s(),
        convergence: engine.convergence().map(|c| c.report()),
    });
}

impl Sim {
    fn main_loop(&mut self, engine: &mut dyn Engine) {
        let mut last_stats = Instant::now();
        while !self.stop {
            if self.paused {
                let wait = STATS_PERIOD.saturating_sub(last_stats.elapsed());
                match self.io.commands.recv_timeout(wait) {
                    Ok(c) => self.handle(c, engine),
                    Err(RecvTimeoutError::Timeout) => {}
                    Err(RecvTimeoutError::Disconnected) => return,
                }
                if last_stats.elapsed() >= STATS_PERIOD {
                    last_stats = Instant::now();
                    self.report(engine);
                }
                continue;
            }
            while let Ok(c) = self.io.commands.try_recv() {
                self.handle(c, engine);
            }
            if self.stop || self.paused {
                continue;
            }
            if let Some(d) = self.config.duration_s {
                let ran_s = engine.time_s() - self.start_time_s;
                if ran_s >= d - 0.5 * engine.period_s() {
                    return;
                }
            }
            for refusal in self.queue.apply_due(engine) {
                self.refuse(refusal.to_string());
            }
            if let Some(sample) = engine.step() {
                self.hand_over(sample);
                self.pace(engine);
            }
            if last_stats.elapsed() >= STATS_PERIOD {
                last_stats = Instant::now();
                self.report(engine);
            }
        }
    }

    /// What the whole run has cost, across resets.
    fn run_cost(&self, engine: &dyn Engine) -> Cost {
        self.cost_before
            .plus(&engine.cost().since(&self.stretch_start))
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
    fn pace(&mut self, engine: &mut dyn Engine) {
        if self.config.pace != Pace::Realtime {
            return;
        }
        loop {
            let sim_ahead = engine.time_s() - self.anchor.1;
            let target = self.anchor.0 + Duration::from_secs_f64(sim_ahead.max(0.0));
            let now = Instant::now();
            if now >= target {
                if now - target > MAX_LAG {
                    self.anchor = (now, engine.time_s());
                }
                return;
            }
            match self.io.commands.recv_timeout(target - now) {
                Ok(c) => {
                    self.handle(c, engine);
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

    fn handle(&mut self, command: Command, engine: &mut dyn Engine) {
        match command {
            Command::Setpoint(s, wire) => self.receive_setpoint(s, wire, engine),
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
                        format!("paused at sim time {:.6} s", engine.time_s()),
                    );
                    Reply {
                        success: true,
                        message: format!("paused at sim time {:.6} s", engine.time_s()),
                    }
                };
                let _ = reply.send(r);
            }
            Command::Resume(reply) => {
                let r = if self.paused {
                    self.paused = false;
                    self.restart_clocks(engine);
                    self.log(
                        Level::Info,
                        format!("resumed at sim time {:.6} s", engine.time_s()),
                    );
                    Reply {
                        success: true,
                        message: format!("resumed at sim time {:.6} s", engine.time_s()),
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
                let before = engine.cost().since(&self.stretch_start);
                let r = match engine.reset() {
                    Ok(()) => {
                        self.cost_before = self.cost_before.plus(&before);
                        self.stretch_start = engine.cost();
                        self.queue.clear();
                        self.reported.clear();
                        self.restart_clocks(engine);
                        self.log(
                            Level::Info,
                            "reset to the scene's initial state (sim time 0)".into(),
                        );
                        Reply {
                            success: true,
                            message: format!(
                                "reset to the initial state at sim time {:.6} s",
                                engine.time_s()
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

    fn restart_clocks(&mut self, engine: &dyn Engine) {
        let now = Instant::now();
        self.anchor = (now, engine.time_s());
        self.window = (now, engine.time_s(), engine.cost(), engine.convergence());
    }

    fn receive_setpoint(&mut self, s: Setpoint, wire: Vec<u8>, engine: &dyn Engine) {
        self.received += 1;
        if s.stamp_ns > 0 && s.due_period(engine.period_s()) < engine.periods() {
            if self.late == 0 {
                self.log(
                    Level::Warn,
                    format!(
                        "{} setpoint {} stamped {} s arrived at sim time {} s: applied at the next period (further late setpoints are counted in /diagnostics, late_setpoints)",
                        s.kind.name(),
                        twin::number(s.value),
                        twin::number(s.stamp_ns as f64 * 1e-9),
                        twin::number(engine.time_s())
                    ),
                );
            }
            self.late += 1;
        }
        let time_s = match self.queue.submit(s, engine) {
            Ok(due_s) => due_s,
            Err(refusal) => {
                self.refuse(refusal.to_string());
                engine.time_s()
            }
        };
        let _ = self.io.events.send(Event::SetpointLogged {
            kind: s.kind,
            wire,
            time_s,
        });
    }

    fn refuse(&mut self, reason: String) {
        self.refused += 1;
        self.log(Level::Warn, format!("refused setpoint: {reason}"));
        self.last_refusal = Some(reason);
    }

    fn behind_text(&self, real_time_factor: f64) -> String {
        let hint = match &self.config.keeps_up {
            Some((tier, rtf)) => format!(
                "the {tier} tier would keep up ({} x real time on the tier table's machine)",
                twin::number(*rtf)
            ),
            None => "no other tier is measured to keep up on this scene".to_string(),
        };
        format!(
            "behind real time: {real_time_factor:.3} x on the {} tier; {hint}",
            self.config.tier
        )
    }

    fn log(&self, level: Level, text: String) {
        let _ = self.io.events.send(Event::Log(level, text));
    }

    fn report(&mut self, engine: &dyn Engine) {
        let (since, sim0, cost0, convergence0) = self.window;
        let wall_s = since.elapsed().as_secs_f64().max(1e-9);
        let warnings = engine.warnings();
        let kinds: HashSet<_> = warnings.iter().map(std::mem::discriminant).collect();
        for w in &warnings {
            if !self.reported.contains(&std::mem::discriminant(w)) {
                self.log(Level::Warn, format!("stability: {w}"));
            }
        }
        self.reported = kinds;
        let cost = engine.cost();
        let convergence = engine.convergence();
        let real_time_factor = (engine.time_s() - sim0) / wall_s;
        let behind =
            (self.config.pace == Pace::Realtime && !self.paused && real_time_factor < BEHIND)
                .then(|| self.behind_text(real_time_factor));
        if let (Some(text), false) = (&behind, self.behind) {
            self.log(Level::Warn, text.clone());
        }
        self.behind = behind.is_some();
        let stats = Stats {
            tier: self.config.tier,
            time_s: engine.time_s(),
            real_time_factor,
            particle_steps_per_s: cost.since(&cost0).particle_steps.map(|n| n / wall_s),
            received: self.received,
            late: self.late,
            refused: self.refused,
            last_refusal: self.last_refusal.clone(),
            dropped_samples: self.dropped,
            warnings: warnings.iter().map(|w| w.to_string()).collect(),
            paused: self.paused,
            behind,
            convergence: convergence
                .map(|c| convergence0.map_or(c, |earlier| c.since(&earlier)).report()),
        };
        self.window = (Instant::now(), engine.time_s(), cost, convergence);
        let _ = self.io.events.send(Event::Stats(stats));
    }
}
