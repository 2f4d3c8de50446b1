//! Progress of long work (sweeps, the stages of a calibration): a bar on a terminal, plain
//! timestamped lines otherwise (a batch log shows progress too), nothing when quiet. Each
//! line gives the units done, the stage's ETA from its own pace, and, when a caller set one,
//! the overall ETA of the work after it.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant, SystemTime};

use indicatif::{ProgressBar, ProgressStyle};

/// How progress is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// An indicatif bar on stderr (a terminal).
    Bar,
    /// Plain timestamped lines on stderr (a log file, a batch job).
    Lines,
    /// Nothing.
    Hidden,
}

impl Mode {
    /// A bar when stderr is a terminal, lines otherwise, nothing when `quiet`.
    pub fn auto(quiet: bool) -> Self {
        if quiet {
            Self::Hidden
        } else if std::io::stderr().is_terminal() {
            Self::Bar
        } else {
            Self::Lines
        }
    }
}

/// UTC time as RFC 3339 to the second (`2026-12-20T23:41:02Z`).
pub fn utc_now() -> String {
    humantime::format_rfc3339_seconds(SystemTime::now()).to_string()
}

/// A duration as `1h 02m`, `4m 05s` or `17s`.
pub fn short_duration(s: f64) -> String {
    if !s.is_finite() || s < 0.0 {
        return "?".into();
    }
    let s = s.round() as u64;
    match (s / 3600, (s % 3600) / 60, s % 60) {
        (0, 0, sec) => format!("{sec}s"),
        (0, m, sec) => format!("{m}m {sec:02}s"),
        (h, m, _) => format!("{h}h {m:02}m"),
    }
}

struct State {
    done: u64,
    /// Units already finished when this process started the stage.
    done_at_start: u64,
    total: u64,
    started: Instant,
    last_line: Instant,
    /// Seconds of work expected after this stage (overall ETA = stage ETA + this).
    after_s: Option<f64>,
    /// Seconds this stage was expected to take before any unit finished.
    prior_s: Option<f64>,
    /// Start times of the units in flight (slots of ended units are `None`).
    running: Vec<Option<Instant>>,
    /// The most units seen in flight at once (the workers).
    workers: usize,
    /// Seconds each unit begun and ended in this process took.
    unit_s: Vec<f64>,
}

/// A unit of work in flight, from [`Progress::begin`] to [`Progress::end`].
#[derive(Debug)]
pub struct Unit(usize);

/// Seconds left for `left` units when a unit takes `mean_s` on average, the units in
/// flight have run for `running_s`, and `workers` run side by side: the running units'
/// remainders plus the queued units' mean, shared by the workers, and never less than the
/// longest remainder of a running unit (the last unit cannot finish sooner). `None` when
/// every running unit has already run longer than the mean and nothing is queued: then
/// the pace says nothing about when they end.
pub fn eta_from_units(mean_s: f64, running_s: &[f64], left: u64, workers: usize) -> Option<f64> {
    if left == 0 {
        return Some(0.0);
    }
    let queued = left.saturating_sub(running_s.len() as u64) as f64;
    let rest: Vec<f64> = running_s.iter().map(|e| (mean_s - e).max(0.0)).collect();
    let longest = rest.iter().copied().fold(0.0, f64::max);
    if queued == 0.0 && longest == 0.0 {
        return None;
    }
    let w = workers.max(running_s.len()).max(1) as f64;
    Some(((rest.iter().sum::<f64>() + queued * mean_s) / w).max(longest))
}

/// Progress of one stage of work, shared by the threads doing it.
pub struct Progress {
    label: String,
    mode: Mode,
    bar: Option<ProgressBar>,
    state: Mutex<State>,
}

impl Progress {
    /// `total` units of work (runs) of which `done` are already finished.
    pub fn new(label: impl Into<String>, total: u64, done: u64, mode: Mode) -> Self {
        let label = label.into();
        let bar = (mode == Mode::Bar).then(|| {
            let pb = ProgressBar::new(total);
            pb.set_style(
                ProgressStyle::with_template(
                    "{msg} [{bar:32}] {pos}/{len} runs, {elapsed} elapsed, stage ETA {eta}",
                )
                .expect("valid template")
                .progress_chars("=> "),
            );
            pb.set_message(label.clone());
            pb.set_position(done);
            pb.reset_eta();
            pb
        });
        let now = Instant::now();
        Self {
            label,
            mode,
            bar,
            state: Mutex::new(State {
                done,
                done_at_start: done,
                total,
                started: now,
                last_line: now,
                after_s: None,
                prior_s: None,
                running: Vec::new(),
                workers: 0,
                unit_s: Vec::new(),
            }),
        }
    }

    /// The expected seconds of the work after this stage, for the overall ETA.
    pub fn set_after(&self, seconds: Option<f64>) {
        self.lock().after_s = seconds;
    }

    /// The expected seconds of this stage before any unit is measured.
    pub fn set_prior(&self, seconds: Option<f64>) {
        self.lock().prior_s = seconds;
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Seconds left in this stage: from the mean duration of the units begun and ended in
    /// this process and the time the running ones have already run ([`eta_from_units`]);
    /// for units counted with [`Progress::inc`] alone, the stage's pace; else the prior.
    fn stage_eta(s: &State) -> Option<f64> {
        let new = s.done.saturating_sub(s.done_at_start);
        let left = s.total.saturating_sub(s.done) as f64;
        if left == 0.0 {
            Some(0.0)
        } else if !s.unit_s.is_empty() {
            let mean = s.unit_s.iter().sum::<f64>() / s.unit_s.len() as f64;
            let running: Vec<f64> = s
                .running
                .iter()
                .flatten()
                .map(|t| t.elapsed().as_secs_f64())
                .collect();
            eta_from_units(mean, &running, left as u64, s.workers)
        } else if new > 0 {
            Some(s.started.elapsed().as_secs_f64() / new as f64 * left)
        } else {
            s.prior_s
                .map(|p| (p - s.started.elapsed().as_secs_f64()).max(0.0))
        }
    }

    /// The status text: units, stage ETA and overall ETA.
    fn status(&self, s: &State) -> String {
        let pct = if s.total > 0 {
            100.0 * s.done as f64 / s.total as f64
        } else {
            100.0
        };
        let eta = Self::stage_eta(s);
        let mut t = format!(
            "{}: {}/{} runs ({pct:.0} %), {} elapsed",
            self.label,
            s.done,
            s.total,
            short_duration(s.started.elapsed().as_secs_f64())
        );
        if s.done < s.total {
            t += &format!(", stage ETA {}", eta.map_or("?".into(), short_duration));
        }
        if let Some(a) = s.after_s {
            let overall = eta.unwrap_or(0.0) + a;
            t += &format!(", overall ETA {}", short_duration(overall));
        }
        t
    }

    /// Prints the status now (lines mode), with `what` appended.
    pub fn line(&self, what: &str) {
        let mut s = self.lock();
        s.last_line = Instant::now();
        if self.mode == Mode::Lines {
            let status = self.status(&s);
            eprintln!(
                "{} {status}{}{what}",
                utc_now(),
                if what.is_empty() { "" } else { " · " }
            );
        }
    }

    /// A unit starts: its duration, once [`Progress::end`] is called, paces the ETA.
    pub fn begin(&self) -> Unit {
        let mut s = self.lock();
        let slot = match s.running.iter().position(Option::is_none) {
            Some(i) => {
                s.running[i] = Some(Instant::now());
                i
            }
            None => {
                s.running.push(Some(Instant::now()));
                s.running.len() - 1
            }
        };
        let n = s.running.iter().flatten().count();
        s.workers = s.workers.max(n);
        Unit(slot)
    }

    /// The unit `u` ended and counts as processed (`what` names it); a `finished` one's
    /// duration paces the ETA (an interrupted or failed one says nothing about the pace).
    pub fn end(&self, u: Unit, finished: bool, what: &str) {
        {
            let mut s = self.lock();
            let started = s.running.get_mut(u.0).and_then(Option::take);
            if let (true, Some(t)) = (finished, started) {
                s.unit_s.push(t.elapsed().as_secs_f64());
            }
        }
        self.inc(what);
    }

    /// One unit finished (`what` names it).
    pub fn inc(&self, what: &str) {
        {
            let mut s = self.lock();
            s.done += 1;
        }
        if let Some(b) = &self.bar {
            b.inc(1);
        }
        self.line(what);
    }

    /// Prints the status if nothing was printed for `every` (lines mode): called from a
    /// heartbeat thread while long units run.
    pub fn heartbeat(&self, every: Duration, what: &str) {
        let due = self.lock().last_line.elapsed() >= every;
        if due {
            self.line(what);
        }
    }

    /// Clears the bar (lines mode: a last line).
    pub fn finish(&self, what: &str) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
        self.line(what);
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }
}

/// Runs `work` while a thread prints a heartbeat line every `every` (lines mode only).
pub fn with_heartbeat<T>(p: &Progress, every: Duration, work: impl FnOnce() -> T) -> T {
    if p.mode() != Mode::Lines {
        return work();
    }
    let stop = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|sc| {
        sc.spawn(|| {
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(250));
                p.heartbeat(every, "running");
            }
        });
        let out = work();
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        out
    })
}

/// CPU time of this process so far (user + system, every thread) [s].
pub fn cpu_seconds() -> f64 {
    #[cfg(unix)]
    {
        // SAFETY: getrusage writes one rusage struct into the memory we hand it and reads
        // nothing else; a zeroed rusage is a valid value of that plain C struct.
        let mut u: libc::rusage = unsafe { std::mem::zeroed() };
        let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
        if rc == 0 {
            let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
            return t(u.ru_utime) + t(u.ru_stime);
        }
        f64::NAN
    }
    #[cfg(not(unix))]
    {
        f64::NAN
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_as_a_person_writes_them() {
        assert_eq!(short_duration(17.4), "17s");
        assert_eq!(short_duration(245.0), "4m 05s");
        assert_eq!(short_duration(3725.0), "1h 02m");
        assert_eq!(short_duration(f64::NAN), "?");
    }

    #[test]
    fn the_stage_eta_follows_the_pace_and_the_overall_adds_what_follows() {
        let p = Progress::new("t", 4, 0, Mode::Hidden);
        p.set_after(Some(100.0));
        p.set_prior(Some(40.0));
        {
            let s = p.lock();
            let st = p.status(&s);
            assert!(st.contains("0/4 runs"), "{st}");
            assert!(st.contains("overall ETA 2m 20s"), "{st}");
        }
        p.inc("one");
        let s = p.lock();
        let eta = Progress::stage_eta(&s).unwrap();
        // One unit in (almost) no time: three more take (almost) no time.
        assert!(eta < 1.0, "{eta}");
    }

    #[test]
    fn the_eta_of_the_last_running_unit_is_what_it_has_left() {
        // Units of 600 s on two workers; one left, running for 500 s: 100 s, not the pace
        // of the whole stage.
        assert_eq!(eta_from_units(600.0, &[500.0], 1, 2), Some(100.0));
        // Two running (100 s and 500 s in), four queued: (500 + 100 + 4·600)/2 = 1500 s.
        assert_eq!(eta_from_units(600.0, &[100.0, 500.0], 6, 2), Some(1500.0));
        // A long remainder bounds the estimate from below.
        assert_eq!(eta_from_units(600.0, &[0.0], 1, 8), Some(600.0));
        // Running past the mean with nothing queued: unknown, not zero.
        assert_eq!(eta_from_units(600.0, &[700.0], 1, 2), None);
        assert_eq!(eta_from_units(600.0, &[], 0, 2), Some(0.0));
        // Queued units only: shared by the workers.
        assert_eq!(eta_from_units(60.0, &[], 4, 2), Some(120.0));
    }

    #[test]
    fn begun_and_ended_units_pace_the_eta() {
        let p = Progress::new("t", 3, 0, Mode::Hidden);
        let a = p.begin();
        let b = p.begin();
        p.end(a, true, "a");
        p.end(b, false, "b stopped");
        let s = p.lock();
        assert_eq!(s.done, 2);
        assert_eq!(s.workers, 2);
        assert_eq!(s.unit_s.len(), 1);
        assert!(s.running.iter().all(Option::is_none));
        // One left, none running, units of (almost) no time.
        assert!(Progress::stage_eta(&s).unwrap() < 1.0);
    }

    #[test]
    fn cpu_time_grows_with_work() {
        let a = cpu_seconds();
        let mut x = 0u64;
        for i in 0..30_000_000u64 {
            x = x.wrapping_add(i * i);
        }
        std::hint::black_box(x);
        let b = cpu_seconds();
        assert!(b > a, "{a} → {b}");
    }
}
