//! The stack as users run it: the real binaries, each test in its own iceoryx2
//! namespace, and no process or shared-memory file left behind.
//!
//! Tip-error bound, on undisturbed cycles (no late or missing command, and no
//! limit, fallback or stale brake changing one, in the last `SETTLE_CYCLES`):
//! the feedforward is exact, so what remains is the mean-velocity approximation
//! `q̄̇ = q̇ − q̈·dt/2`, an O(q⃛·dt²) error of ~1e-8 rad per cycle for these tasks
//! (measured: 1e-9 to 4e-7 m). 1e-6 m leaves margin for the end of the settle
//! window. Disturbed cycles measure the machine's scheduling, not the method:
//! their error is reported, not asserted.

mod common;

use std::time::Duration;

use common::*;

const TIP_BOUND_M: f64 = 1e-6;
/// Stalls of 20–120 ms were measured on the 2-core VM: a 50-cycle deadline keeps
/// the arm from braking on each of them, so tracking can be measured at all.
const TEST_DEADLINE: &str = "deadline_ms=50";

fn check_tracking(task: &str, ik: &str) {
    let _guard = serial();
    let ns = namespace(&format!("{}{}", &task[..3], ik));
    let (code, s, _) = run_stack(&ns, &["--task", task, "--ik", ik, "--set", TEST_DEADLINE]);
    assert_eq!(code, 0, "summary: {s:#}");
    assert_eq!(s["ok"], true, "{:?}", s["problems"]);
    assert_eq!(s["lost_cycles"], 0);
    assert!(s["max_joint_speed_ratio"].as_f64().unwrap() <= 1.0 + 1e-9);
    let cycles = s["cycles"].as_u64().unwrap();
    let planned = if task == "circle" { 3.1 } else { 2.1 };
    assert!(
        cycles as f64 >= planned * 1000.0 - 1.0,
        "ran {cycles} cycles"
    );
    let undisturbed = s["undisturbed_cycles"].as_u64().unwrap();
    assert!(
        undisturbed * 4 >= cycles,
        "only {undisturbed} of {cycles} cycles undisturbed"
    );
    let err = s["max_tip_error_undisturbed_m"].as_f64().unwrap();
    assert!(
        err <= TIP_BOUND_M,
        "{task}/{ik}: tip error {err:e} m on undisturbed cycles"
    );
    assert_eq!(s["latency_ns"]["hops"].as_object().unwrap().len(), 5);
    assert!(s["latency_ns"]["end_to_end"]["p50"].as_u64().unwrap() > 0);
    assert_no_leftovers(&ns);
}

#[test]
fn circle_with_polygon_ik() {
    check_tracking("circle", "polygon");
}

#[test]
fn circle_with_pinv_ik() {
    check_tracking("circle", "pinv");
}

#[test]
fn structure_change_with_polygon_ik() {
    check_tracking("structure-change", "polygon");
}

/// A line-first sequence through the stack: the IK follows L_k P̄_m with link
/// k bent during the changes, exactly (tasks/line-first.toml).
#[test]
fn line_first_task_with_polygon_ik() {
    check_tracking("line-first", "polygon");
}

/// The paper's network as the IK: it is off by decimetres (see `polyarm
/// claims`), but the stack stays within every limit and completes the circle.
#[test]
fn circle_with_nn_ik_stays_within_limits() {
    let _guard = serial();
    let ns = namespace("cirnn");
    let (code, s, _) = run_stack(
        &ns,
        &["--task", "circle", "--ik", "nn", "--set", TEST_DEADLINE],
    );
    assert_eq!(code, 0, "summary: {s:#}");
    assert_eq!(s["ok"], true, "{:?}", s["problems"]);
    assert_eq!(s["ik"], "nn");
    assert_eq!(s["lost_cycles"], 0);
    assert!(s["max_joint_speed_ratio"].as_f64().unwrap() <= 1.0 + 1e-9);
    let rms = s["rms_tip_error_m"].as_f64().unwrap();
    assert!(rms > 1e-3 && rms < 1.0, "tip error rms {rms} m");
    assert_no_leftovers(&ns);
}

/// The bottle with the network: no joint limit is exceeded and no cycle is
/// lost, but the tip misses the inspection point by far more than 1 mm, so the
/// run is not ok. The paper's "higher precision" does not hold here.
///
/// The network's references run into the glass; the certificate keeps every
/// link d_safe from it all the same, which is asserted apart from the
/// inspection miss that makes the run not ok.
#[test]
fn bottle_with_nn_ik_stays_within_limits_but_misses_the_point() {
    let _guard = serial();
    let ns = namespace("botnn");
    let (code, s, _) = run_stack(&ns, &["--task", "bottle", "--ik", "nn", "--no-record"]);
    assert_ne!(code, 0);
    assert_eq!(s["ok"], false);
    let problems = s["problems"].to_string();
    assert!(problems.contains("from inspection point 1"), "{problems}");
    assert!(!problems.contains("limit violations"), "{problems}");
    assert!(!problems.contains("clearance"), "{problems}");
    let cv = &s["clearance_violations"];
    let d_safe = cv["margin_m"].as_f64().unwrap();
    let clearance = s["min_clearance_m"].as_f64().unwrap();
    assert!(
        clearance >= d_safe - 1e-3,
        "min clearance {clearance} m: {cv}"
    );
    assert_eq!(cv["obstacles"]["count"], 0, "{cv}");
    eprintln!(
        "bottle with nn: min clearance {clearance} m, {} refused, {} relaxed cycles",
        s["refused_cycles"], s["fallback_cycles"]
    );
    assert_eq!(s["lost_cycles"], 0);
    let nearest = s["inspection"][0]["nearest_m"].as_f64().unwrap();
    assert!(nearest > 0.01, "the tip came {nearest} m from the point");
    assert_no_leftovers(&ns);
}

/// The pseudo-inverse tracks the tip only. During a structure change the tip
/// does not move, so the pinv arm does not change structure: it holds still.
#[test]
fn structure_change_with_pinv_ik_holds_still() {
    check_tracking("structure-change", "pinv");
    let _guard = serial();
    let ns = namespace("scpinv2");
    let (_, s, _) = run_stack(
        &ns,
        &[
            "--task",
            "structure-change",
            "--ik",
            "pinv",
            "--set",
            TEST_DEADLINE,
        ],
    );
    assert!(
        s["max_joint_speed_ratio"].as_f64().unwrap() < 1e-6,
        "{}",
        s["max_joint_speed_ratio"]
    );
    assert_no_leftovers(&ns);
}

/// Swap the IK while the task runs: SIGTERM the polygon IK, start the pinv one.
/// Safety holds the arm meanwhile; the new IK starts from the measured joints,
/// and the arm finishes the task on the path without exceeding any limit. In
/// lockstep and with the planner and the IK two cycles ahead: the new IK gets
/// the window of setpoints safety still needs, because the planner sends it
/// again while task time stands still.
#[test]
fn live_ik_swap_resumes_within_limits() {
    let _guard = serial();
    for lead in ["lead_ms=0", "lead_ms=2"] {
        let ns = namespace("swap");
        let mut p = Procs::new(&ns);
        let common = ["--set", "links=3", "--set", TEST_DEADLINE, "--set", lead];
        start_circle(&mut p, &common, "ik_polygon", &["--solver", "polygon"]);
        // Swap early in the circle, while the sinusoid profile is still slow: the
        // hold then leaves the arm a short way behind, and the rest of the task is
        // long enough to catch up within the limits. The 400 ms count from
        // the loop closing, not from the start (start-up time varies here).
        let started = std::time::Instant::now();
        while !p.log("arm_sim").contains("loop closed") {
            assert!(
                started.elapsed() < Duration::from_secs(30),
                "{lead}: no loop"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        std::thread::sleep(Duration::from_millis(400));
        p.signal("ik_polygon", libc::SIGTERM);
        assert!(
            p.wait("ik_polygon", Duration::from_secs(5)).success(),
            "{lead}: {}",
            p.log("ik_polygon")
        );
        // A gap well past the 50-cycle deadline, so safety must hold the arm.
        std::thread::sleep(Duration::from_millis(200));
        p.start(
            "ik_pinv",
            "ik",
            &[&common[..], &["--solver", "pinv"]].concat(),
        );
        let arm = p.wait("arm_sim", Duration::from_secs(30));
        assert!(arm.success(), "{lead}: {}", p.log("arm_sim"));
        for name in ["planner", "safety", "ik_pinv"] {
            assert!(
                p.wait(name, Duration::from_secs(10)).success(),
                "{lead} {name}: {}",
                p.log(name)
            );
        }
        let a = p.report("arm_sim");
        let planner = p.report("planner");
        let safety = p.report("safety");
        assert_eq!(a["completed"], true, "{lead}");
        assert_no_violations(&a, lead);
        assert!(
            p.report("ik_pinv")["cycles"].as_u64().unwrap() > 500,
            "{lead}: the new IK drove the arm"
        );
        assert!(
            p.report("ik_polygon")["cycles"].as_u64().unwrap() > 100,
            "{lead}: the old IK drove it first"
        );
        assert!(
            safety["stale_stops"].as_u64().unwrap() >= 1,
            "{lead}: safety held the arm during the gap"
        );
        assert!(
            planner["resent_setpoints"].as_u64().unwrap() >= 1,
            "{lead}: the planner sent its window again while the arm was held"
        );
        // Back on the path by the end (the settle hold is 0.1 s).
        let end = planner["final_tip_error_m"].as_f64().unwrap();
        assert!(end <= TIP_BOUND_M, "{lead}: final tip error {end:e} m");
        p.clean();
        assert_no_leftovers(&ns);
    }
}

/// A lead miss: with the planner and the IK two cycles ahead, SIGSTOP the IK
/// for 150 ms. Safety uses the references it holds, then finds none for the
/// state that comes (a lead miss), brakes within the limits after the
/// default 3-cycle deadline, and resumes once the IK comes back with the
/// window the planner sent again; the task completes on the path, no cycle
/// lost.
#[test]
fn a_lead_miss_brakes_then_resumes() {
    let _guard = serial();
    let ns = namespace("leadmiss");
    let mut p = Procs::new(&ns);
    let common = ["--set", "links=3", "--set", "lead_ms=2"];
    start_circle(&mut p, &common, "ik", &[]);
    std::thread::sleep(Duration::from_millis(1200));
    p.signal("ik", libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(150));
    p.signal("ik", libc::SIGCONT);
    for name in ["arm_sim", "planner", "safety", "ik"] {
        assert!(
            p.wait(name, Duration::from_secs(30)).success(),
            "{name}: {}",
            p.log(name)
        );
    }
    let (a, s, planner, ik) = (
        p.report("arm_sim"),
        p.report("safety"),
        p.report("planner"),
        p.report("ik"),
    );
    assert_eq!(a["completed"], true);
    assert_eq!(a["lost_cycles"], 0, "{a:#}");
    assert_no_violations(&a, "lead miss");
    assert_eq!(s["lead_cycles"], 2);
    // Safety polls for each state from shortly before it, and warms its
    // filter there on the cycle to come (`Stage::warm`): most cycles.
    let (rehearsed, cycles) = (
        s["rehearsals"].as_u64().unwrap(),
        s["cycles"].as_u64().unwrap(),
    );
    assert!(
        rehearsed >= cycles / 10,
        "rehearsed {rehearsed} of {cycles} cycles"
    );
    let misses = s["lead_misses"].as_u64().unwrap();
    assert!(misses >= 1, "{s:#}");
    // Every miss has one cause. The IK was stopped while the states came, and
    // their setpoints were out in time: it began to solve them late.
    let causes = &s["lead_miss_causes"];
    let sum: u64 = causes
        .as_object()
        .expect("lead_miss_causes")
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(sum, misses, "{causes:#}");
    assert!(
        causes["ik_started_late"].as_u64().unwrap() >= 1,
        "the stopped IK: {causes:#}"
    );
    assert!(
        s["stale_stops"].as_u64().unwrap() >= 1,
        "safety braked: {s:#}"
    );
    // 150 ms at 1 kHz, less the 2-cycle lead and the 3-cycle deadline (a
    // loaded machine may tick fewer times while the IK is stopped).
    assert!(s["stale_cycles"].as_u64().unwrap() >= 50, "{s:#}");
    assert!(a["braking_cycles"].as_u64().unwrap() >= 50, "{a:#}");
    assert!(planner["resent_setpoints"].as_u64().unwrap() >= 1);
    assert!(ik["resent_references"].as_u64().unwrap() >= 1, "{ik:#}");
    let end = planner["final_tip_error_m"].as_f64().unwrap();
    assert!(end <= TIP_BOUND_M, "final tip error {end:e} m");
    p.clean();
    assert_no_leftovers(&ns);
}

/// SIGKILL the IK mid-task with the default 3-cycle deadline: safety brakes the
/// arm to rest within the acceleration limit and no other process fails. The
/// killed IK leaves files behind; the next node in the namespace cleans them.
#[test]
fn sigkill_ik_brakes_to_rest_and_stale_files_are_cleaned() {
    let _guard = serial();
    let ns = namespace("kill");
    let mut p = Procs::new(&ns);
    let common = ["--set", "links=3"];
    start_circle(&mut p, &common, "ik", &[]);
    std::thread::sleep(Duration::from_millis(1500));
    p.signal("ik", libc::SIGKILL);
    let killed = p.wait("ik", Duration::from_secs(5));
    assert!(!killed.success());
    std::thread::sleep(Duration::from_millis(800));
    let stale = leftovers(&ns).len();
    assert!(stale > 0);
    // Stop the planner, so nothing drives the arm again; then a new node in the
    // namespace (a second IK, idle without setpoints) removes the dead IK's
    // resources on creation.
    p.signal("planner", libc::SIGTERM);
    assert!(
        p.wait("planner", Duration::from_secs(5)).success(),
        "{}",
        p.log("planner")
    );
    p.start("ik2", "ik", &common);
    std::thread::sleep(Duration::from_millis(300));
    p.signal("ik2", libc::SIGTERM);
    assert!(
        p.wait("ik2", Duration::from_secs(5)).success(),
        "{}",
        p.log("ik2")
    );
    for name in ["safety", "arm_sim"] {
        p.signal(name, libc::SIGTERM);
        let status = p.wait(name, Duration::from_secs(5));
        assert!(
            status.success(),
            "{name} did not survive the IK's death: {}",
            p.log(name)
        );
    }
    let a = p.report("arm_sim");
    let velocities = a["final_velocities"].as_array().unwrap();
    // At rest as arm_sim defines it: every |q̇_i| ≤ 1e-9 rad/s.
    assert!(
        velocities.iter().all(|v| v.as_f64().unwrap().abs() <= 1e-9),
        "arm at rest: {velocities:?}"
    );
    assert_eq!(a["limit_violations"]["acceleration"]["count"], 0);
    assert!(a["max_joint_accel_ratio"].as_f64().unwrap() <= 1.0 + 1e-9);
    assert!(a["max_joint_speed_ratio"].as_f64().unwrap() <= 1.0 + 1e-9);
    assert!(p.report("safety")["stale_stops"].as_u64().unwrap() >= 1);
    // No dead node remains: what is left belongs to nodes that exited cleanly.
    let out = std::process::Command::new(POLYARM)
        .args(["clean", "--namespace", &ns])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("removed 0 dead node"),
        "the IK's stale files were already cleaned: {text}"
    );
    assert_no_leftovers(&ns);
}

/// The command topic has exactly one publisher: a second safety is refused.
#[test]
fn second_safety_is_refused() {
    let _guard = serial();
    let ns = namespace("twosafety");
    let mut p = Procs::new(&ns);
    let circle = ["--task", "circle", "--set", "links=3"];
    p.start("safety1", "safety", &circle);
    std::thread::sleep(Duration::from_millis(500));
    p.start("safety2", "safety", &circle);
    let second = p.wait("safety2", Duration::from_secs(10));
    assert_eq!(second.code(), Some(1));
    let log = p.log("safety2");
    assert!(
        log.contains("safety/command already has its one publisher"),
        "{log}"
    );
    assert_eq!(log.lines().filter(|l| l.starts_with("error:")).count(), 1);
    p.signal("safety1", libc::SIGTERM);
    assert!(p.wait("safety1", Duration::from_secs(5)).success());
    p.clean();
    assert_no_leftovers(&ns);
}

/// Safety never runs blind: without a task it refuses to start, in one line.
#[test]
fn safety_refuses_to_start_without_a_task() {
    let ns = namespace("notask");
    let out = std::process::Command::new(POLYARM)
        .args(["node", "safety", "--set", &format!("namespace=\"{ns}\"")])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    let errors: Vec<&str> = err.lines().filter(|l| l.contains("error")).collect();
    assert_eq!(errors.len(), 1, "{err}");
    assert!(errors[0].contains("safety needs --task"), "{err}");
    assert!(leftovers(&ns).is_empty());
}

/// Two stacks at once, each in its own namespace, both finish their task.
/// (Cycle timing is not asserted here: two stacks share two cores.)
#[test]
fn parallel_namespaces_do_not_interfere() {
    let _guard = serial();
    let a = namespace("para");
    let b = namespace("parb");
    let (ra, rb) = std::thread::scope(|s| {
        let ja = s.spawn(|| run_stack(&a, &["--task", "circle", "--set", TEST_DEADLINE]));
        let jb = s.spawn(|| run_stack(&b, &["--task", "structure-change", "--set", TEST_DEADLINE]));
        (ja.join().unwrap(), jb.join().unwrap())
    });
    for (s, task) in [(&ra.1, "circle"), (&rb.1, "structure-change")] {
        assert_eq!(s["task"], task);
        let problems = s["problems"].as_array().unwrap();
        assert!(
            !problems
                .iter()
                .any(|p| p.as_str().unwrap().contains("did not complete")),
            "{problems:?}"
        );
        assert!(s["cycles"].as_u64().unwrap() > 2000);
    }
    assert_no_leftovers(&a);
    assert_no_leftovers(&b);
}

/// Bad input is refused before any process starts, with one line naming it.
#[test]
fn bad_config_and_task_are_refused_before_start() {
    for (args, needle) in [
        (&["run", "--set", "no_such_key=1"][..], "no_such_key"),
        (
            &["run", "--set", "limits.joint_velocity=[1.0, 2.0]"],
            "limits.joint_velocity",
        ),
        (&["run", "--task", "no-such-task"], "no-such-task"),
        (&["run", "--task", "circle", "--links", "6"], "3 links"),
        (&["run", "--rate", "0"], "rate_hz"),
        // A /dev/shm smaller than the stack's segments: refused, never a SIGBUS.
        (
            &["run", "--set", "shm_limit_mib=1"],
            "only 1.0 MiB is available",
        ),
    ] {
        let out = std::process::Command::new(POLYARM)
            .args(args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

/// Velocity limits low enough to bind (the circle needs 1.23× of 1.5 rad/s):
/// the QP is active, no joint exceeds its limit, and the tip-velocity term keeps
/// the tip closer to the path than per-joint clamping does (w = 0, where the QP
/// optimum is the clamp).
#[test]
fn binding_limits_keep_the_tip_on_course_better_than_clamping() {
    let _guard = serial();
    let mut errors = Vec::new();
    for (tag, weight) in [
        ("qp", "safety.tip_weight=100"),
        ("clamp", "safety.tip_weight=0"),
    ] {
        let ns = namespace(&format!("bind{tag}"));
        let (code, s, _) = run_stack(
            &ns,
            &[
                "--task",
                "circle",
                "--set",
                TEST_DEADLINE,
                "--set",
                "limits.joint_velocity=1.5",
                "--set",
                weight,
            ],
        );
        assert_eq!(code, 0, "{tag}: {:?}", s["problems"]);
        assert!(
            s["qp_active_cycles"].as_u64().unwrap() > 100,
            "{tag}: QP active {}",
            s["qp_active_cycles"]
        );
        assert!(s["max_joint_speed_ratio"].as_f64().unwrap() <= 1.0 + 1e-9);
        assert!(
            s["planned_max_joint_speed_ratio"].as_f64().unwrap() > 1.1,
            "the limits must bind"
        );
        errors.push(s["rms_tip_error_m"].as_f64().unwrap());
        assert_no_leftovers(&ns);
    }
    let (qp, clamp) = (errors[0], errors[1]);
    assert!(
        qp < 0.5 * clamp,
        "rms tip error: QP {qp:e} m vs clamping {clamp:e} m"
    );
}

/// The circle under a wall its plan passes 0.034 m below (inside d_safe =
/// 0.05 m): the barrier rows steer the arm along the wall and the run
/// completes, and no tick comes inside d_safe (the certificate refuses any
/// command whose brake could; without rows it still would, but the arm then
/// stops at the wall instead of sliding along it).
#[test]
fn barrier_rows_keep_the_arm_off_a_wall() {
    let _guard = serial();
    let circle = planner::task::BUILTIN
        .iter()
        .find(|(n, _)| *n == "circle")
        .unwrap()
        .1;
    let walled = format!("{circle}\n[[obstacle]]\npoints = [[-1.0, 1.72], [0.6, 1.72]]\n");
    let ns = namespace("wall");
    let dir = scratch(&format!("{ns}-task"));
    let task = dir.join("walled.toml");
    std::fs::write(&task, &walled).unwrap();
    let (code, s, _) = run_stack(
        &ns,
        &[
            "--task",
            task.to_str().unwrap(),
            "--set",
            TEST_DEADLINE,
            "--set",
            "safety.barrier_rows=8",
        ],
    );
    assert_eq!(code, 0, "{:?}", s["problems"]);
    assert!(s["max_joint_speed_ratio"].as_f64().unwrap() <= 1.0 + 1e-9);
    assert!(
        s["qp_active_cycles"].as_u64().unwrap() > 10,
        "the barrier must act"
    );
    assert_eq!(s["clearance_violations"]["obstacles"]["count"], 0);
    let clearance = s["min_clearance_m"].as_f64().unwrap();
    assert!(clearance >= 0.05 - 1e-6, "with barrier rows: {clearance} m");
    assert_no_leftovers(&ns);
}

/// `polyarm run` supervises: when a child dies, it stops arm_sim first, which
/// brakes the arm to rest within its limits, then the others; it reports which
/// child died and how, fails, and still leaves nothing behind.
#[test]
fn launcher_reports_a_dead_child_and_stops_the_rest() {
    let _guard = serial();
    let ns = namespace("dead");
    let dir = scratch(&ns);
    let run = std::process::Command::new(POLYARM)
        .args([
            "run",
            "--task",
            "point",
            "--duration",
            "20",
            "--set",
            &format!("namespace=\"{ns}\""),
        ])
        .arg("--out")
        .arg(&dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // The launcher writes pids.json once all four children are started.
    let start = std::time::Instant::now();
    let pids = loop {
        let found = std::fs::read_dir(&dir)
            .ok()
            .and_then(|mut rd| rd.next())
            .and_then(|e| e.ok())
            .map(|e| e.path().join("pids.json"))
            .filter(|p| p.exists());
        if let Some(p) = found {
            std::thread::sleep(Duration::from_millis(50));
            break serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(p).unwrap())
                .unwrap();
        }
        assert!(start.elapsed() < Duration::from_secs(20), "no pids.json");
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(Duration::from_millis(1000));
    // SAFETY: the IK child of the launcher this test started.
    unsafe { libc::kill(pids["ik"].as_u64().unwrap() as i32, libc::SIGKILL) };
    let out = run.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("ik was killed by signal 9 (SIGKILL)"),
        "{text}"
    );
    for (role, pid) in pids.as_object().unwrap() {
        assert!(
            !alive(pid.as_u64().unwrap() as u32),
            "{role} outlived the launcher"
        );
    }
    let run_dir = std::fs::read_dir(&dir)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(s["faults"][0]["process"], "ik", "{s}");
    assert_eq!(s["faults"][0]["respawned"], false);
    assert_eq!(s["exits"]["ik"], "was killed by signal 9 (SIGKILL)");
    for role in ["arm_sim", "safety", "planner"] {
        assert_eq!(
            s["exits"][role], "exited with status 0",
            "{role}: {}",
            s["exits"]
        );
    }
    assert_eq!(s["stop_requested"], true);
    let (rest, bound) = (
        s["time_to_rest_s"].as_f64().unwrap(),
        s["rest_bound_s"].as_f64().unwrap(),
    );
    assert!(rest <= bound, "at rest after {rest} s, bound {bound} s");
    // At rest as arm_sim defines it: every |q̇_i| ≤ 1e-9 rad/s.
    for v in s["final_velocities"].as_array().unwrap() {
        assert!(
            v.as_f64().unwrap().abs() <= 1e-9,
            "{}",
            s["final_velocities"]
        );
    }
    for kind in ["velocity", "acceleration", "position"] {
        assert_eq!(s["limit_violations"][kind]["count"], 0, "{kind}");
    }
    assert_no_leftovers(&ns);
}
