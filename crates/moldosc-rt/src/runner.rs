//! A simulation stepped in wall-clock time on a thread of its own.
//!
//! The loop owns the [`Simulation`]; clients reach it only through a short
//! mutex-protected exchange (latest outputs, status, the externally written
//! command) and a request queue it drains between steps, so no client can
//! stall it. Step `k` is due at `start + k·period`; when the loop falls
//! behind, steps run back to back until it has caught up, and every step that
//! starts more than [`LATE_FRACTION`] of a period after its slot is counted as
//! late. A stall longer than [`MAX_CATCH_UP_S`] (the process stopped, the
//! machine suspended) is not caught up: the schedule restarts from now and the
//! status counts the stall and the time lost, so that one stale command is not
//! applied for hundreds of back-to-back steps. The watchdog counts steps, not
//! wall time: catch-up steps without a fresh command count as silence.

use std::collections::VecDeque;
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use std::f64::consts::TAU;

use moldosc_core::simulation::{
    Oscillation, Reference, Sample, Simulation, Snapshot,
};
use moldosc_core::waveform::Waveform;

use crate::error::{RealtimeError, Result};
use crate::scheduling::{self, Scheduling};
pub use crate::packet::PacketCounts;
use crate::packet::{
    decode_packet, encode_measurement, encode_measurement_v3, encode_welcome, is_newer, nonce, random_seed,
    Command, Key, Measurement, Packet, Rejection, FLAG_WATCHDOG, WELCOMES_PER_STEP,
};
use crate::stats::LatenessHistogram;

/// What a recorded sample holds, by the core's channel names (`moldosc_core::channels::CHANNELS`).
pub const RECORDED_CHANNELS: [&str; 10] = [
    "time", "reference", "piston", "mold", "mold_velocity", "pressure_a", "pressure_b", "spool", "command", "mold_force",
];

/// A step is late when it starts this fraction of a period after its slot.
pub const LATE_FRACTION: f64 = 0.1;

/// Longest lateness \[s\] a late loop catches up with back-to-back steps; a longer stall restarts the
/// schedule (the worst stall seen in a 10-minute soak on the development VM was 30 ms).
pub const MAX_CATCH_UP_S: f64 = 0.1;

/// Below this the loop spins instead of sleeping (sleep overshoots by ~60 µs).
const SPIN: Duration = Duration::from_micros(150);

/// Most run/reset/save/restore requests waiting for the loop; one more is refused as busy (the loop
/// takes them all at its next step, so only a flood fills it).
const REQUEST_QUEUE: usize = 16;

#[derive(Debug, Clone)]
pub struct RealtimeOptions {
    /// Steps per second (the simulation's own control period must match).
    pub rate_hz: f64,
    /// External mode: the command comes from clients; the watchdog applies.
    pub external: bool,
    /// Silence after which the valve goes to `safe_command` \[s\].
    pub watchdog_s: f64,
    /// Spool command of the safe position \[m\] (the one that holds the load).
    pub safe_command: f64,
    /// Largest accepted spool command magnitude \[m\] (the spool's travel).
    pub command_limit: f64,
    /// Where to listen for command packets (measurements go back to the sender).
    pub udp: Option<SocketAddr>,
    /// With a key, only authenticated (version 3) packets are read, bound to the run's nonce, and
    /// measurements are signed; without one, version 1 (unauthenticated: the caller allows it on loopback only).
    pub key: Option<Key>,
    /// The only source addresses whose packets are read (empty: any).
    pub allow: Vec<IpAddr>,
    /// Real-time scheduling of the loop's thread and locked memory (None: the system's default).
    pub scheduling: Option<Scheduling>,
    /// Keep every sample (up to `record_limit`).
    pub record: bool,
    pub record_limit: usize,
    /// Samples the live tap keeps for a reader (a web view) between two takes; when full the oldest go,
    /// so a reader that stops reading never holds the loop up nor fills the memory (0: no tap).
    pub live: usize,
    /// Where the piston meets its end stops, `±` \[m\] (None: the plant has none).
    pub end_stops: Option<f64>,
}

/// How far off a stop's surface the piston must be for the status to say it left the stop \[m\].
pub const END_STOP_CLEARANCE: f64 = 1e-5;

/// Entries of [`Status::silences`].
pub const SILENCE_BUCKETS: usize = 16;

/// What the loop reports.
#[derive(Debug, Clone, Default)]
pub struct Status {
    pub running: bool,
    pub steps: u64,
    pub late_steps: u64,
    /// Steps that found no fresh command since the previous one (external mode).
    pub steps_without_command: u64,
    pub lateness: LatenessHistogram,
    pub watchdog_tripped: bool,
    pub watchdog_trips: u64,
    /// Stalls longer than [`MAX_CATCH_UP_S`], and the wall time \[s\] the simulated clock lost in them.
    pub stalls: u64,
    pub stalled_s: f64,
    pub packets: PacketCounts,
    pub sim_time: f64,
    /// Why the loop stopped by itself (the simulation diverged), if it did.
    pub error: Option<String>,
    /// The loop thread's scheduling policy (`SCHED_FIFO 50`, `SCHED_OTHER`).
    pub scheduling: String,
    /// The longest run of steps without a fresh command between two commands (external mode).
    pub longest_silence_steps: u64,
    /// Those runs by length: entry `k` counts runs of `2^k … 2^(k+1) − 1` steps (the last: longer).
    pub silences: [u64; SILENCE_BUCKETS],
    /// The end stop the piston rests on after the latest step: +1 (extended), −1 (retracted), 0 (neither).
    pub on_end_stop: i8,
    /// Steps that ended with the piston on an end stop.
    pub end_stop_steps: u64,
}

enum Request {
    Run(bool),
    Reset(Box<Snapshot>),
    Save(Sender<Snapshot>),
    Restore(Box<Snapshot>),
    /// New stroke amplitude [m] and frequency [Hz] of the internal reference.
    Oscillation(f64, f64),
    FilterZeta(f64),
    /// New modification ratio of the skewed waveform, applied at the piston's next top dead centre.
    Alpha(f64),
}

struct Exchange {
    status: Status,
    latest: Option<Sample>,
    /// A command written by a client other than UDP (OPC UA, Python).
    written_command: Option<f64>,
    /// The latest reference amplitude and frequency asked for, and filter width: a new value
    /// replaces one the loop has not taken yet, so any number of writes costs the loop one change.
    oscillation: Option<(f64, f64)>,
    zeta: Option<f64>,
    alpha: Option<f64>,
    recording: Vec<Row>,
    live: VecDeque<Row>,
    /// Samples the live tap dropped since its last take (its reader fell behind).
    live_dropped: u64,
}

/// One sample in [`RECORDED_CHANNELS`] order.
pub type Row = [f64; RECORDED_CHANNELS.len()];

fn row(sample: &Sample) -> Row {
    let p = &sample.plant;
    [
        sample.time,
        sample.reference,
        p.piston,
        p.mold,
        p.mold_velocity,
        p.pressure_a,
        p.pressure_b,
        p.spool,
        sample.command,
        p.mold_force,
    ]
}

/// Handle to the real-time loop.
pub struct Runner {
    exchange: Arc<Mutex<Exchange>>,
    stop: Arc<AtomicBool>,
    requests: SyncSender<Request>,
    thread: Option<JoinHandle<()>>,
    udp_address: Option<SocketAddr>,
    initial: Snapshot,
    options: RealtimeOptions,
    /// The served waveform's kind (its α can change only where it is skewed).
    waveform: &'static str,
}

fn lock(m: &Mutex<Exchange>) -> std::sync::MutexGuard<'_, Exchange> {
    // A panicking client thread must not take the plant down with it.
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl Runner {
    /// Starts the loop (paused) on its own thread.
    pub fn spawn(sim: Simulation, options: RealtimeOptions) -> Result<Self> {
        if !(options.rate_hz.is_finite() && options.rate_hz > 0.0) {
            return Err(RealtimeError::Rate(options.rate_hz));
        }
        if (sim.period() * options.rate_hz - 1.0).abs() > 1e-9 {
            return Err(RealtimeError::RateMismatch {
                period: sim.period(),
                rate_hz: options.rate_hz,
            });
        }
        if !(options.watchdog_s.is_finite() && options.watchdog_s > 0.0) {
            return Err(RealtimeError::Watchdog(options.watchdog_s));
        }
        let socket = match options.udp {
            Some(addr) => {
                let s = UdpSocket::bind(addr)
                    .map_err(|source| RealtimeError::Listen { address: addr, source })?;
                s.set_nonblocking(true).map_err(RealtimeError::Socket)?;
                Some(s)
            }
            None => None,
        };
        let udp_address = socket.as_ref().and_then(|s| s.local_addr().ok());
        let exchange = Arc::new(Mutex::new(Exchange {
            status: Status::default(),
            latest: None,
            written_command: None,
            oscillation: None,
            zeta: None,
            alpha: None,
            recording: Vec::new(),
            live: VecDeque::with_capacity(options.live),
            live_dropped: 0,
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let (requests, inbox) = mpsc::sync_channel(REQUEST_QUEUE);
        let initial = sim.snapshot();
        let waveform = match sim.reference() {
            Reference::Oscillation(o) => o.waveform.kind(),
            Reference::Held(_) => "held",
        };
        let seed = random_seed()?;
        let worker = Worker {
            sim,
            options: options.clone(),
            exchange: exchange.clone(),
            stop: stop.clone(),
            inbox,
            socket,
            peer: None,
            last_sequence: None,
            seed,
            nonces: 0,
            nonce: options.key.as_ref().map_or(0, |key| nonce(key, &seed, 0)),
            welcomes: 0,
            silent_steps: u64::MAX,
            watchdog_steps: (options.watchdog_s * options.rate_hz).ceil().max(1.0) as u64,
            fresh: false,
            status: Status::default(),
            reshape: None,
        };
        if options.scheduling.is_some() {
            scheduling::lock_memory()?;
        }
        // The thread puts itself under the scheduling asked for before its first step, and says whether it could.
        let (ready, started) = mpsc::sync_channel(1);
        let asked = options.scheduling;
        let thread = std::thread::Builder::new()
            .name("moldosc-realtime".into())
            .spawn(move || {
                let mut worker = worker;
                let applied = asked.as_ref().map_or(Ok(()), scheduling::apply).map(|()| scheduling::describe());
                let refused = applied.is_err();
                // The worker's own status says it from its first publication on (the exchange's is set for
                // readers before that): read back from the exchange, it raced the caller's write.
                if let Ok(policy) = &applied {
                    worker.status.scheduling = policy.clone();
                }
                let _ = ready.send(applied);
                if !refused {
                    worker.run();
                }
            })
            .map_err(RealtimeError::Thread)?;
        match started.recv() {
            Ok(Ok(policy)) => lock(&exchange).status.scheduling = policy,
            Ok(Err(refusal)) => {
                let _ = thread.join();
                return Err(refusal);
            }
            Err(_) => return Err(RealtimeError::NoAnswer),
        }
        Ok(Self {
            exchange,
            stop,
            requests,
            thread: Some(thread),
            udp_address,
            initial,
            options,
            waveform,
        })
    }

    pub fn udp_address(&self) -> Option<SocketAddr> {
        self.udp_address
    }

    fn send(&self, r: Request) -> Result<()> {
        self.requests.try_send(r).map_err(|e| match e {
            TrySendError::Full(_) => RealtimeError::Busy(REQUEST_QUEUE),
            TrySendError::Disconnected(_) => RealtimeError::Stopped,
        })
    }

    /// Runs (`true`) or pauses the stepping; the clock restarts from now.
    pub fn run(&self, running: bool) -> Result<()> {
        self.send(Request::Run(running))
    }

    /// Back to the initial state (the static equilibrium).
    pub fn reset(&self) -> Result<()> {
        self.send(Request::Reset(Box::new(self.initial.clone())))
    }

    pub fn save(&self) -> Result<Snapshot> {
        let (tx, rx) = mpsc::channel();
        self.send(Request::Save(tx))?;
        rx.recv_timeout(Duration::from_secs(2))
            .map_err(|_| RealtimeError::NoAnswer)
    }

    pub fn restore(&self, snapshot: Snapshot) -> Result<()> {
        self.send(Request::Restore(Box::new(snapshot)))
    }

    /// Changes the width `ζ` of the internal filters from the next step.
    pub fn set_filter_zeta(&self, zeta: f64) -> Result<()> {
        if self.options.external {
            return Err(RealtimeError::FiltersAreExternal);
        }
        if !(zeta.is_finite() && zeta > 0.0 && zeta <= 1.0) {
            return Err(RealtimeError::Zeta(zeta));
        }
        lock(&self.exchange).zeta = Some(zeta);
        Ok(())
    }

    /// Changes the internal reference to `amplitude` \[m\] at `frequency_hz`
    /// from the next step, phase-continuously (the filters follow).
    pub fn set_oscillation(&self, amplitude: f64, frequency_hz: f64) -> Result<()> {
        if self.options.external {
            return Err(RealtimeError::ReferenceIsExternal);
        }
        if !(amplitude.is_finite()
            && amplitude >= 0.0
            && frequency_hz.is_finite()
            && frequency_hz > 0.0)
        {
            return Err(RealtimeError::Oscillation { amplitude, frequency_hz });
        }
        lock(&self.exchange).oscillation = Some((amplitude, frequency_hz));
        Ok(())
    }

    /// Changes the skewed waveform's modification ratio: the new shape takes
    /// over at the piston's next top dead centre, where position and velocity
    /// of both shapes agree (bumpless).
    pub fn set_waveform_alpha(&self, alpha: f64) -> Result<()> {
        if self.options.external {
            return Err(RealtimeError::ReferenceIsExternal);
        }
        if self.waveform != "skewed" {
            return Err(RealtimeError::NotSkewed(self.waveform));
        }
        if alpha.is_nan() || alpha.abs() > moldosc_core::waveform::MAX_SKEW {
            return Err(RealtimeError::Alpha(alpha));
        }
        lock(&self.exchange).alpha = Some(alpha);
        Ok(())
    }

    /// Writes the spool command (external mode; UDP commands write it too).
    pub fn write_command(&self, command: f64) -> Result<()> {
        if !self.options.external {
            return Err(RealtimeError::CommandIsInternal);
        }
        if !(command.is_finite() && command.abs() <= self.options.command_limit) {
            return Err(RealtimeError::Command {
                command,
                limit: self.options.command_limit,
            });
        }
        lock(&self.exchange).written_command = Some(command);
        Ok(())
    }

    pub fn status(&self) -> Status {
        lock(&self.exchange).status.clone()
    }

    pub fn latest(&self) -> Option<Sample> {
        lock(&self.exchange).latest
    }

    /// The recorded samples, in [`RECORDED_CHANNELS`] order, emptied.
    pub fn take_recording(&self) -> Vec<Row> {
        std::mem::take(&mut lock(&self.exchange).recording)
    }

    /// The live tap's samples since the last take, oldest first, and how many it dropped in between
    /// (at most `live` are kept). The buffer is swapped out under the lock, so the loop waits for a
    /// pointer swap at most, however slow the reader.
    pub fn take_live(&self) -> (Vec<Row>, u64) {
        let fresh = VecDeque::with_capacity(self.options.live);
        let mut ex = lock(&self.exchange);
        let rows = std::mem::replace(&mut ex.live, fresh);
        (rows.into(), std::mem::take(&mut ex.live_dropped))
    }

    /// Stops the loop and waits for its thread.
    pub fn shutdown(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Runner {
    fn drop(&mut self) {
        self.shutdown();
    }
}

struct Worker {
    sim: Simulation,
    options: RealtimeOptions,
    exchange: Arc<Mutex<Exchange>>,
    stop: Arc<AtomicBool>,
    inbox: Receiver<Request>,
    socket: Option<UdpSocket>,
    peer: Option<SocketAddr>,
    last_sequence: Option<u32>,
    /// The run's random seed and how many nonces were drawn from it: the current nonce is the
    /// `nonces`-th; commands under any other (another run's, or from before a reset) are stale.
    seed: [u8; 16],
    nonces: u64,
    /// The current nonce (0 without a key: version 1 has none).
    nonce: u64,
    /// Welcomes sent in the current step.
    welcomes: usize,
    /// Steps since the last fresh command (external mode): the watchdog's measure.
    silent_steps: u64,
    watchdog_steps: u64,
    fresh: bool,
    status: Status,
    /// A change of the skewed waveform's α and the waveform phase \[rad\] of the top dead centre it waits for.
    reshape: Option<(f64, f64)>,
}

impl Worker {
    fn run(mut self) {
        let period = Duration::from_secs_f64(1.0 / self.options.rate_hz);
        let late = period.mul_f64(LATE_FRACTION);
        let mut origin = Instant::now();
        let mut k: u32 = 0;
        while !self.stop.load(Ordering::SeqCst) {
            while let Ok(request) = self.inbox.try_recv() {
                if self.handle(request) {
                    origin = Instant::now();
                    k = 0;
                }
            }
            let (oscillation, zeta, alpha) = {
                let mut x = lock(&self.exchange);
                (x.oscillation.take(), x.zeta.take(), x.alpha.take())
            };
            if let Some(alpha) = alpha {
                self.handle(Request::Alpha(alpha));
            }
            if let Some((amplitude, frequency)) = oscillation {
                self.handle(Request::Oscillation(amplitude, frequency));
            }
            if let Some(zeta) = zeta {
                self.handle(Request::FilterZeta(zeta));
            }
            if !self.status.running {
                std::thread::sleep(Duration::from_millis(1));
                self.publish();
                continue;
            }
            let due = origin + period * k;
            let now = Instant::now();
            if due > now + SPIN {
                std::thread::sleep(due - now - SPIN);
            }
            while Instant::now() < due {
                std::hint::spin_loop();
            }
            let mut lateness = Instant::now().saturating_duration_since(due);
            if lateness.as_secs_f64() > MAX_CATCH_UP_S {
                self.status.stalls += 1;
                self.status.stalled_s += lateness.as_secs_f64();
                origin = Instant::now();
                k = 0;
                lateness = Duration::ZERO;
            }
            self.status.lateness.add(lateness.as_secs_f64());
            if lateness > late {
                self.status.late_steps += 1;
            }
            self.receive();
            if let Err(e) = self.tick() {
                self.status.error = Some(e.to_string());
                self.status.running = false;
            }
            k = k.wrapping_add(1);
            if k == u32::MAX {
                origin = due;
                k = 0;
            }
            self.publish();
        }
        self.publish();
    }

    /// Applies a request; `true` when the loop's clock must restart.
    fn handle(&mut self, request: Request) -> bool {
        match request {
            Request::Run(running) => {
                let restart = running && !self.status.running;
                self.status.running = running && self.status.error.is_none();
                if restart {
                    // The first step's command must not be judged by the pause.
                    self.silent_steps = 0;
                    self.send_measurement(None);
                }
                restart
            }
            Request::Reset(s) => {
                // A new nonce: the controller learns it from the next measurement (or a hello) and counts its
                // packets from the start again; every packet sent before the reset is stale from now on.
                self.last_sequence = None;
                self.nonces += 1;
                if let Some(key) = &self.options.key {
                    self.nonce = nonce(key, &self.seed, self.nonces);
                }
                self.restore(&s);
                false
            }
            Request::Restore(s) => {
                self.restore(&s);
                false
            }
            Request::Save(tx) => {
                let _ = tx.send(self.sim.snapshot());
                false
            }
            Request::FilterZeta(zeta) => {
                let _ = self.sim.set_filter_zeta(zeta);
                false
            }
            Request::Alpha(alpha) => {
                if let Reference::Oscillation(o) = self.sim.reference() {
                    let fits = Waveform::skewed(alpha)
                        .and_then(|w| w.check_sampling(o.frequency.frequency_hz(self.sim.time()), self.options.rate_hz));
                    if fits.is_err() {
                        return false;
                    }
                    // The unwrapped phase of the next top dead centre of the shape now served.
                    let theta = o.waveform_phase(self.sim.time());
                    let top = o.waveform.top_phase();
                    let next = top + TAU * ((theta - top) / TAU).ceil();
                    self.reshape = Some((alpha, next));
                }
                false
            }
            Request::Oscillation(amplitude, frequency) => {
                let t = self.sim.time();
                if let Reference::Oscillation(o) = self.sim.reference() {
                    // A shape the samples cannot carry at the new frequency is not served (the client was told).
                    if o.waveform.check_sampling(frequency, self.options.rate_hz).is_err() {
                        return false;
                    }
                    // One point from now on, whatever was set before: O(1) per step however many writes.
                    if let Ok(schedule) = o.frequency.stepped_at(t, frequency) {
                        let changed = Oscillation { amplitude, frequency: schedule, ..o.clone() };
                        let _ = self.sim.set_reference(Reference::Oscillation(changed));
                    }
                }
                false
            }
        }
    }

    fn receive(&mut self) {
        // Out of `self` while the packets are judged (which changes the sequence state); put back below.
        let Some(socket) = self.socket.take() else { return };
        self.welcomes = 0;
        // Longer datagrams are cut to the buffer and counted as truncated.
        let mut buf = [0u8; 512];
        while let Ok((len, from)) = socket.recv_from(&mut buf) {
            self.status.packets.received += 1;
            if !self.options.allow.is_empty() && !self.options.allow.contains(&from.ip()) {
                self.status.packets.not_allowed += 1;
                continue;
            }
            let decoded = decode_packet(&buf[..len.min(buf.len())], self.options.command_limit,
                                        self.options.key.as_ref());
            let accepted = match decoded {
                Ok(Packet::Hello(challenge)) => {
                    self.welcome(&socket, from, challenge);
                    continue;
                }
                Ok(Packet::Command(c)) => self.accept(c),
                Err(rejection) => Err(rejection),
            };
            match accepted {
                Ok(c) => {
                    self.status.packets.applied += 1;
                    self.peer = Some(from);
                    if self.options.external {
                        let _ = self.sim.set_command(c.command);
                        self.fresh = true;
                    }
                }
                Err(rejection) => {
                    let p = &mut self.status.packets;
                    *match rejection {
                        Rejection::Truncated => &mut p.truncated,
                        Rejection::Malformed => &mut p.malformed,
                        Rejection::Unauthenticated => &mut p.unauthenticated,
                        Rejection::OutOfRange => &mut p.out_of_range,
                        Rejection::Duplicate => &mut p.duplicate,
                        Rejection::Stale => &mut p.stale,
                    } += 1;
                }
            }
        }
        self.socket = Some(socket);
    }

    /// Answers an authenticated hello, to its sender only, with the nonce and the last sequence applied under
    /// it (a restarted controller goes on from there). The peer the measurements go to is not changed: only
    /// an applied command does that.
    fn welcome(&mut self, socket: &UdpSocket, to: SocketAddr, challenge: u64) {
        let Some(key) = self.options.key else { return };
        if self.welcomes >= WELCOMES_PER_STEP {
            self.status.packets.hellos_dropped += 1;
            return;
        }
        self.welcomes += 1;
        self.status.packets.hellos += 1;
        match socket.send_to(&encode_welcome(&key, self.nonce, challenge, self.last_sequence), to) {
            Ok(_) => self.status.packets.sent += 1,
            Err(_) => self.status.packets.send_errors += 1,
        }
    }

    /// A well-formed command is applied if it is under the current nonce (with a key) and follows the last
    /// one applied under it.
    fn accept(&mut self, c: Command) -> std::result::Result<Command, Rejection> {
        if self.options.key.is_some() && c.nonce != self.nonce {
            return Err(Rejection::Stale);
        }
        if let Some(last) = self.last_sequence {
            is_newer(c.sequence, last)?;
        }
        self.last_sequence = Some(c.sequence);
        Ok(c)
    }

    /// A new α waits for the top dead centre it was scheduled at.
    fn apply_reshape(&mut self) -> Result<()> {
        let Some((alpha, at)) = self.reshape else { return Ok(()) };
        if let Reference::Oscillation(o) = self.sim.reference() {
            if o.waveform_phase(self.sim.time()) >= at {
                let reshaped = o.reshaped_at_top(Waveform::skewed(alpha)?);
                self.sim.set_reference(Reference::Oscillation(reshaped))?;
                self.reshape = None;
            }
        }
        Ok(())
    }

    fn restore(&mut self, snapshot: &Snapshot) {
        if self.sim.restore(snapshot).is_ok() {
            self.status.error = None;
            self.status.sim_time = self.sim.time();
        }
    }

    fn tick(&mut self) -> Result<()> {
        if self.options.external {
            if let Some(u) = lock(&self.exchange).written_command.take() {
                self.sim.set_command(u)?;
                self.fresh = true;
            }
            if self.fresh {
                if self.silent_steps > 0 && self.silent_steps < u64::MAX {
                    // A silence between two commands ends (not the wait for the first one).
                    self.status.longest_silence_steps = self.status.longest_silence_steps.max(self.silent_steps);
                    let bucket = (63 - self.silent_steps.leading_zeros() as usize).min(SILENCE_BUCKETS - 1);
                    self.status.silences[bucket] += 1;
                }
                self.silent_steps = 0;
            } else {
                self.status.steps_without_command += 1;
                self.silent_steps = self.silent_steps.saturating_add(1);
            }
            self.fresh = false;
            let silent = self.silent_steps >= self.watchdog_steps;
            if silent && !self.status.watchdog_tripped {
                self.status.watchdog_tripped = true;
                self.status.watchdog_trips += 1;
            } else if !silent && self.status.watchdog_tripped {
                self.status.watchdog_tripped = false;
            }
            if self.status.watchdog_tripped {
                self.sim
                    .set_command(self.options.safe_command)
                    ?;
            }
        }
        self.apply_reshape()?;
        let sample = self.sim.step()?;
        self.status.steps += 1;
        self.status.sim_time = self.sim.time();
        if self.options.record || self.options.live > 0 {
            let mut ex = lock(&self.exchange);
            if self.options.record && ex.recording.len() < self.options.record_limit {
                ex.recording.push(row(&sample));
            }
            if self.options.live > 0 {
                if ex.live.len() == self.options.live {
                    ex.live.pop_front();
                    ex.live_dropped += 1;
                }
                ex.live.push_back(row(&sample));
            }
        }
        let after = self.sim.outputs()?;
        if let Some(position) = self.options.end_stops {
            // On a stop from its surface on; off it once clear of the surface by END_STOP_CLEARANCE (a piston
            // resting on the surface would flicker between the two).
            let side = f64::from(self.status.on_end_stop);
            self.status.on_end_stop = if side != 0.0 && side * after.piston > position - END_STOP_CLEARANCE {
                self.status.on_end_stop
            } else if after.piston >= position {
                1
            } else if after.piston <= -position {
                -1
            } else {
                0
            };
            self.status.end_stop_steps += u64::from(self.status.on_end_stop != 0);
        }
        self.send_measurement(Some(after));
        lock(&self.exchange).latest = Some(Sample {
            time: self.sim.time(),
            plant: after,
            ..sample
        });
        Ok(())
    }

    /// Sends the state at the current time to the last controller heard from.
    fn send_measurement(&mut self, outputs: Option<moldosc_core::PlantOutputs>) {
        let (Some(socket), Some(peer)) = (&self.socket, self.peer) else {
            return;
        };
        let Some(o) = outputs.or_else(|| self.sim.outputs().ok()) else {
            return;
        };
        let m = Measurement {
            flags: if self.status.watchdog_tripped {
                FLAG_WATCHDOG
            } else {
                0
            },
            step: self.status.steps as u32,
            acknowledged: self.last_sequence.unwrap_or(0),
            values: [
                self.sim.time(),
                o.piston,
                o.mold,
                o.mold_velocity,
                o.pressure_a,
                o.pressure_b,
                o.spool,
                self.sim.command(),
            ],
        };
        let sent = match &self.options.key {
            Some(key) => socket.send_to(&encode_measurement_v3(key, self.nonce, &m), peer),
            None => socket.send_to(&encode_measurement(&m), peer),
        };
        match sent {
            Ok(_) => self.status.packets.sent += 1,
            Err(_) => self.status.packets.send_errors += 1,
        }
    }

    fn publish(&self) {
        lock(&self.exchange).status = self.status.clone();
    }
}
