//! Progress of long jobs on stderr: a live bar on a terminal, a line every
//! few percent (or 30 s) in logs.
use std::io::IsTerminal;
use std::time::Instant;

pub struct Progress {
    total: u64,
    first: u64,
    started: Instant,
    last_line: Instant,
    last_percent: u64,
    live: bool,
}

impl Progress {
    /// `done` of `total` units are already finished (a resumed job).
    pub fn new(total: u64, done: u64) -> Self {
        Self {
            total,
            first: done,
            started: Instant::now(),
            last_line: Instant::now(),
            last_percent: done * 100 / total.max(1),
            live: std::io::stderr().is_terminal(),
        }
    }

    /// The job's length changed (a time budget cut it).
    pub fn set_total(&mut self, total: u64) {
        self.total = total;
    }

    /// Reports `done` units with `status` (loss, PSNR, ...).
    pub fn update(&mut self, done: u64, status: &str) {
        let percent = done * 100 / self.total.max(1);
        let quiet_due = percent >= self.last_percent + 5
            || self.last_line.elapsed().as_secs() >= 30
            || done == self.total;
        if !self.live && !quiet_due {
            return;
        }
        if self.live && self.last_line.elapsed().as_millis() < 100 && done != self.total {
            return;
        }
        self.last_line = Instant::now();
        self.last_percent = percent;
        let secs = self.started.elapsed().as_secs_f64();
        let rate = (done - self.first.min(done)) as f64 / secs.max(1e-9);
        let eta = if rate > 0.0 {
            format_duration((self.total - done.min(self.total)) as f64 / rate)
        } else {
            "?".into()
        };
        let width = 24;
        let filled = (done * width / self.total.max(1)) as usize;
        let bar = format!(
            "[{}{}]",
            "#".repeat(filled),
            "-".repeat(width as usize - filled.min(width as usize))
        );
        let line = format!(
            "{bar} {done}/{}  {status}  {rate:.2} it/s  ETA {eta}",
            self.total
        );
        if self.live {
            eprint!("\r\x1b[K{line}");
        } else {
            eprintln!("{line}");
        }
    }

    /// Ends the live line.
    pub fn finish(&self) {
        if self.live {
            eprintln!();
        }
    }
}

pub fn format_duration(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    match s {
        0..=59 => format!("{s}s"),
        60..=3599 => format!("{}m{:02}s", s / 60, s % 60),
        _ => format!("{}h{:02}m", s / 3600, s % 3600 / 60),
    }
}
