//! Aggregates the per-scope GPU times of many frames into a table and JSON.
use super::recorder::{ScopeTime, Work};

#[derive(Clone, Debug, Default)]
pub struct ScopeStats {
    pub name: String,
    /// Names of the enclosing scopes and this one, joined by '/'.
    pub path: String,
    pub depth: u32,
    pub samples_ns: Vec<f64>,
    /// What the scope's counting kernels tallied over all samples.
    pub work: Option<Work>,
}

/// The device's measured limits that counted work is set against.
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    /// Independent FMA chains (crate::bench::fma_peak_gflops).
    pub gflops: f64,
    /// A streaming copy, bytes read plus written (crate::bench::copy_bandwidth_gbs).
    pub gbytes_per_s: f64,
}

impl ScopeStats {
    pub fn mean_ns(&self) -> f64 {
        self.samples_ns.iter().sum::<f64>() / self.samples_ns.len().max(1) as f64
    }
    pub fn min_ns(&self) -> f64 {
        self.samples_ns
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
    }
    pub fn max_ns(&self) -> f64 {
        self.samples_ns.iter().copied().fold(0.0, f64::max)
    }
}

/// Scopes in first-seen (tree) order; the same path of scope names is one row.
#[derive(Clone, Debug, Default)]
pub struct Profile {
    pub scopes: Vec<ScopeStats>,
    pub frames: usize,
}

impl Profile {
    pub fn add_frame(&mut self, times: &[ScopeTime]) {
        self.frames += 1;
        // Scopes arrive in start order, so enclosing scopes come first.
        let mut stack: Vec<&str> = Vec::new();
        for t in times {
            stack.truncate(t.depth as usize);
            stack.push(&t.name);
            let path = stack.join("/");
            let s = match self.scopes.iter_mut().position(|s| s.path == path) {
                Some(i) => &mut self.scopes[i],
                None => {
                    self.scopes.push(ScopeStats {
                        name: t.name.clone(),
                        path,
                        depth: t.depth,
                        ..ScopeStats::default()
                    });
                    self.scopes.last_mut().unwrap()
                }
            };
            s.samples_ns.push(t.ns);
            if let Some(w) = t.work {
                *s.work.get_or_insert_with(Work::default) += w;
            }
        }
    }

    /// Time of one scope per frame (a scope may run several times a frame).
    fn per_frame_ns(&self, s: &ScopeStats) -> f64 {
        s.samples_ns.iter().sum::<f64>() / self.frames.max(1) as f64
    }

    /// Share of the frame: per-frame time of the scope over that of all top-level scopes.
    pub fn share(&self, s: &ScopeStats) -> f64 {
        let frame: f64 = self
            .scopes
            .iter()
            .filter(|s| s.depth == 0)
            .map(|s| self.per_frame_ns(s))
            .sum();
        self.per_frame_ns(s) / frame.max(1e-9)
    }

    /// Times per pass; with `limits`, also each call's counted work and its
    /// rates as shares of the measured FMA peak and copy bandwidth.
    pub fn table(&self, limits: Option<Limits>) -> String {
        let mut out = format!(
            "{:<28} {:>7} {:>11} {:>11} {:>11} {:>7}",
            "pass", "calls", "mean ms", "min ms", "max ms", "share"
        );
        if limits.is_some() {
            out += &format!(" {:>10} {:>9} {:>6} {:>6}", "MFLOP", "MB", "peak", "bw");
        }
        out += "\n";
        for s in &self.scopes {
            let name = format!("{}{}", "  ".repeat(s.depth as usize), s.name);
            out += &format!(
                "{:<28} {:>7} {:>11.4} {:>11.4} {:>11.4} {:>6.1}%",
                name,
                s.samples_ns.len(),
                s.mean_ns() / 1e6,
                s.min_ns() / 1e6,
                s.max_ns() / 1e6,
                100.0 * self.share(s)
            );
            if let (Some(limits), Some(w)) = (limits, s.work) {
                let calls = s.samples_ns.len().max(1) as f64;
                let ns: f64 = s.samples_ns.iter().sum::<f64>().max(1e-9);
                out += &format!(
                    " {:>10.2} {:>9.2} {:>5.1}% {:>5.1}%",
                    w.flops / calls / 1e6,
                    w.bytes / calls / 1e6,
                    100.0 * w.flops / ns / limits.gflops,
                    100.0 * w.bytes / ns / limits.gbytes_per_s
                );
            } else if limits.is_some() {
                out += &format!(" {:>10} {:>9} {:>6} {:>6}", "-", "-", "-", "-");
            }
            out += "\n";
        }
        out
    }

    pub fn to_json(&self) -> String {
        let rows: Vec<String> = self
            .scopes
            .iter()
            .map(|s| {
                let calls = s.samples_ns.len().max(1) as f64;
                let work = s.work.map_or(String::new(), |w| {
                    format!(
                        ",\"flops_per_call\":{},\"bytes_per_call\":{}",
                        w.flops / calls,
                        w.bytes / calls
                    )
                });
                format!(
                    "{{\"name\":{},\"depth\":{},\"calls\":{},\"mean_ms\":{},\"min_ms\":{},\"max_ms\":{}{work}}}",
                    json_string(&s.name),
                    s.depth,
                    s.samples_ns.len(),
                    s.mean_ns() / 1e6,
                    s.min_ns() / 1e6,
                    s.max_ns() / 1e6
                )
            })
            .collect();
        format!(
            "{{\"frames\":{},\"scopes\":[{}]}}",
            self.frames,
            rows.join(",")
        )
    }
}

/// Chrome trace (about://tracing, Perfetto) of frames: one complete event
/// per scope, frames laid end to end, the nesting depth as the thread.
pub fn chrome_trace(frames: &[Vec<ScopeTime>]) -> String {
    let mut events = Vec::new();
    let mut offset_us = 0.0;
    for frame in frames {
        let mut end: f64 = 0.0;
        for t in frame {
            events.push(format!(
                "{{\"name\":{},\"ph\":\"X\",\"pid\":0,\"tid\":{},\"ts\":{:.3},\"dur\":{:.3}}}",
                json_string(&t.name),
                t.depth,
                offset_us + t.start_ns / 1e3,
                t.ns / 1e3
            ));
            end = end.max((t.start_ns + t.ns) / 1e3);
        }
        offset_us += end;
    }
    format!("{{\"traceEvents\":[{}]}}", events.join(","))
}

pub fn json_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out += "\\\"",
            '\\' => out += "\\\\",
            c if (c as u32) < 0x20 => out += &format!("\\u{:04x}", c as u32),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}
