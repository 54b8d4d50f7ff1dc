//! `polyarm top --namespace NS`: a live view of a running stack, refreshed
//! a few times a second. It is an observer like the recorder: one subscriber
//! per topic, polled, never woken by a publisher; it takes one observer place
//! and leaves the stack's counts as they are.

use std::collections::{BTreeMap, VecDeque};
use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use bus::messages::{flags, phase};
use bus::time::now_ns;

#[derive(Debug, clap::Parser)]
pub struct TopArgs {
    /// Namespace of the running stack.
    #[arg(long, default_value = "main")]
    pub namespace: String,
    /// Refresh period, ms.
    #[arg(long, default_value_t = 250)]
    pub interval_ms: u64,
    /// Print each frame as plain text instead of the terminal view (for logs).
    #[arg(long)]
    pub plain: bool,
    /// Stop after this many frames (0: until `q`, Ctrl-C, or the stack ends).
    #[arg(long, default_value_t = 0)]
    pub frames: u64,
}

/// The statistics window, ns.
const WINDOW_NS: u64 = 1_000_000_000;
/// A state no command covers this many cycles later counts as lost.
const LOST_AFTER_CYCLES: u64 = 10;

/// One command's hop latencies, µs: state→planner, planner→ik, ik→safety, state→command.
type Hops = [f64; 4];
const HOP_NAMES: [&str; 4] = [
    "lead state->planner",
    "planner->ik",
    "ik->safety",
    "state->command",
];

#[derive(Default)]
struct Window {
    /// Arrival times (ns) per topic.
    arrivals: BTreeMap<&'static str, VecDeque<u64>>,
    /// (arrival, hops, flags) of the commands.
    commands: VecDeque<(u64, Hops, u32)>,
    /// (arrival, cycle) of running states, for the lost count.
    states: VecDeque<(u64, u64)>,
    /// The newest cycle each command covered up to, from since_cycle.
    covered: VecDeque<(u64, u64)>,
    newest_state: Option<u64>,
    phase: u32,
    run_cycle: i64,
    links: u32,
    done: bool,
}

impl Window {
    fn arrive(&mut self, topic: &'static str, t: u64) {
        self.arrivals.entry(topic).or_default().push_back(t);
    }

    fn drain(&mut self, taps: &bus::open::Taps) {
        let t = now_ns();
        taps.state.drain(|h, _| {
            self.arrive("arm/state", t);
            // Warm-up states are not owed a command.
            if h.phase == phase::RUNNING {
                self.states.push_back((t, h.cycle));
            }
            self.newest_state = Some(h.cycle);
            self.phase = h.phase;
            self.run_cycle = h.run_cycle;
            self.links = h.links;
            self.done |= h.phase == phase::DONE;
        });
        taps.setpoint.drain(|_| self.arrive("planner/setpoint", t));
        taps.reference.drain(|_, _| self.arrive("ik/reference", t));
        taps.command.drain(|h, _| {
            self.arrive("safety/command", t);
            // The recorder's hops, so that both show the same numbers.
            let l = record::derive::Deriver::latency(h);
            let hops = [
                l.state_to_planner_us,
                l.planner_to_ik_us,
                l.ik_to_safety_us,
                l.state_to_command_us,
            ];
            self.commands.push_back((t, hops, h.flags));
            self.covered.push_back((h.since_cycle, h.cycle));
        });
        taps.trace.drain(|_, _| self.arrive("arm/trace", t));
        taps.tracking.drain(|_| self.arrive("planner/tracking", t));
        let old = t.saturating_sub(WINDOW_NS);
        for q in self.arrivals.values_mut() {
            while q.front().is_some_and(|&a| a < old) {
                q.pop_front();
            }
        }
        while self.commands.front().is_some_and(|c| c.0 < old) {
            self.commands.pop_front();
        }
        while self.states.front().is_some_and(|c| c.0 < old) {
            self.states.pop_front();
        }
        let oldest_state = self.states.front().map_or(u64::MAX, |s| s.1);
        while self.covered.front().is_some_and(|c| c.1 < oldest_state) {
            self.covered.pop_front();
        }
    }

    /// States of the window that no command answered within `LOST_AFTER_CYCLES`.
    fn lost(&self) -> usize {
        let newest = self.newest_state.unwrap_or(0);
        self.states
            .iter()
            .filter(|(_, c)| c + LOST_AFTER_CYCLES <= newest)
            .filter(|(_, c)| !self.covered.iter().any(|(a, b)| a <= c && c <= b))
            .count()
    }
}

fn pct(mut v: Vec<f64>, q: f64) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// CPU seconds (user + system) of a process, from /proc.
fn cpu_s(pid: i32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let after = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Some(ticks / hz.max(1.0))
}

struct Cpu {
    last: BTreeMap<i32, (Instant, f64)>,
}

impl Cpu {
    /// Per alive node: name, PID and CPU share since the last frame.
    fn sample(&mut self, namespace: &bus::Namespace) -> Vec<(String, i32, f64)> {
        let mut out = Vec::new();
        for (name, pid) in namespace.alive_nodes() {
            let now = Instant::now();
            let share = match (cpu_s(pid), self.last.get(&pid)) {
                (Some(c), Some((t, c0))) => {
                    let dt = now.duration_since(*t).as_secs_f64();
                    if dt > 0.0 {
                        (c - c0) / dt
                    } else {
                        f64::NAN
                    }
                }
                _ => f64::NAN,
            };
            if let Some(c) = cpu_s(pid) {
                self.last.insert(pid, (now, c));
            }
            out.push((name, pid, share));
        }
        out.sort_by(|a, b| (&a.0, a.1).cmp(&(&b.0, b.1)));
        out
    }
}

fn frame(ns: &str, w: &Window, procs: &[(String, i32, f64)]) -> String {
    let mut s = String::new();
    let phase = match w.phase {
        phase::WARMUP => "warm-up",
        phase::RUNNING => "running",
        _ => "done",
    };
    s += &format!(
        "polyarm top — namespace '{ns}'  {} links  {phase}  task cycle {}\n\n",
        w.links, w.run_cycle
    );
    s += &format!("{:<12} {:>8} {:>7}\n", "process", "pid", "cpu %");
    for (name, pid, share) in procs {
        let cpu = if share.is_finite() {
            format!("{:.1}", share * 100.0)
        } else {
            "-".into()
        };
        s += &format!("{name:<12} {pid:>8} {cpu:>7}\n");
    }
    s += &format!("\n{:<18} {:>9}\n", "topic", "rate Hz");
    for topic in [
        "arm/state",
        "planner/setpoint",
        "ik/reference",
        "safety/command",
        "arm/trace",
        "planner/tracking",
    ] {
        let n = w.arrivals.get(topic).map_or(0, VecDeque::len);
        s += &format!("{topic:<18} {n:>9}\n");
    }
    s += &format!(
        "\n{:<22} {:>9} {:>9}   (last second, µs)\n",
        "hop", "p50", "p99"
    );
    for (i, name) in HOP_NAMES.iter().enumerate() {
        let v: Vec<f64> = w.commands.iter().map(|c| c.1[i]).collect();
        s += &format!(
            "{name:<22} {:>9.1} {:>9.1}\n",
            pct(v.clone(), 0.5),
            pct(v, 0.99)
        );
    }
    let count = |bit: u32| w.commands.iter().filter(|c| c.2 & bit != 0).count();
    s += &format!(
        "\nlast second: commands {}  QP-active {}  stale {}  fallback {}  lost {}\n",
        w.commands.len(),
        count(flags::QP_ACTIVE),
        count(flags::STALE),
        count(flags::FALLBACK),
        w.lost()
    );
    s
}

pub fn run(args: TopArgs) -> anyhow::Result<ExitCode> {
    let ns = bus::Namespace::local(&args.namespace);
    let node = ns.create_node("top")?;
    let taps = bus::open::tap(&node, &ns)?;
    let mut window = Window::default();
    let mut cpu = Cpu {
        last: BTreeMap::new(),
    };
    let interval = Duration::from_millis(args.interval_ms.max(20));
    let mut terminal = if args.plain {
        None
    } else {
        Some(ratatui::init())
    };
    let mut frames = 0u64;
    let mut seen_stack = false;
    let mut next = Instant::now() + interval;
    let result = (|| -> anyhow::Result<()> {
        loop {
            // Drain often, draw at the interval: a subscriber buffers 128
            // samples. Ctrl-C or SIGTERM (in --plain mode) ends the wait.
            if node.wait(Duration::from_millis(5)).is_err() {
                return Ok(());
            }
            window.drain(&taps);
            if terminal.is_some() && ratatui::crossterm::event::poll(Duration::ZERO)? {
                if let ratatui::crossterm::event::Event::Key(k) = ratatui::crossterm::event::read()?
                {
                    if matches!(k.code, ratatui::crossterm::event::KeyCode::Char('q' | 'c')) {
                        return Ok(());
                    }
                }
            }
            if Instant::now() < next {
                continue;
            }
            next += interval;
            let procs = cpu.sample(&ns);
            let text = frame(&args.namespace, &window, &procs);
            match &mut terminal {
                Some(t) => {
                    t.draw(|f| {
                        let p = ratatui::widgets::Paragraph::new(text.as_str()).block(
                            ratatui::widgets::Block::bordered().title(" polyarm top (q quits) "),
                        );
                        f.render_widget(p, f.area());
                    })?;
                }
                None => {
                    let mut out = std::io::stdout().lock();
                    writeln!(out, "{text}")?;
                    out.flush()?;
                }
            }
            frames += 1;
            let stack_up = procs
                .iter()
                .any(|(n, _, _)| n == config::Role::ArmSim.name());
            seen_stack |= stack_up;
            if (args.frames > 0 && frames >= args.frames)
                || window.done
                || (seen_stack && !stack_up)
            {
                return Ok(());
            }
        }
    })();
    if terminal.is_some() {
        ratatui::restore();
    }
    drop(taps);
    drop(node);
    // The stack may have ended while top held its node: the last one out
    // removes the namespace's files.
    let _ = ns.clean();
    result?;
    Ok(ExitCode::SUCCESS)
}
