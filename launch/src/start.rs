//! The start of `polyarm run`: the recorder (and with `--live` the viewer)
//! first, so that it taps every topic before the loop closes, then this half's processes; and the lines
//! that say what runs where.

use std::path::PathBuf;
use std::process::Child;
use std::time::Instant;

use anyhow::Context;
use config::Role;

use crate::args::{IkChoice, RunArgs};
use crate::folder::{role_names, RunFiles};
use crate::prepare::Prepared;
use crate::supervisor::{RespawnPolicy, Spawner, Supervisor};

/// What the start made besides the supervised processes.
pub struct Launched {
    /// When the launch began.
    pub started: Instant,
    /// `polyarm node recorder`, and the file it writes (none with `--no-record`).
    pub recorder: Option<Child>,
    pub recording: Option<PathBuf>,
    /// `polyarm node viewer` with `--live`.
    pub live: Option<crate::live::Live>,
    /// The roles started, the link included.
    pub roles: Vec<String>,
    /// The IK that runs: a solver's name, or `external`.
    pub ik_name: &'static str,
}

/// Starts the recorder, so that it taps every topic before the loop closes,
/// then this half's processes (without the IK under `--ik external`).
pub(crate) fn start(
    args: &RunArgs,
    prepared: &Prepared,
    files: &RunFiles,
) -> anyhow::Result<(Supervisor, Launched)> {
    let config = &prepared.config;
    let exe = std::env::current_exe().context("locating the polyarm binary")?;
    let launch_ns = bus::time::now_ns();
    let started = Instant::now();
    let spawner = Spawner {
        exe,
        run_dir: files.dir.clone(),
        config_path: files.config.clone(),
        task_path: files.task.clone(),
        launch_ns,
        profile: args.profile,
        duration: args.duration,
        floor: args.floor,
    };
    let external_ik = args.ik == Some(IkChoice::External);
    let ik_name = if external_ik {
        "external"
    } else {
        config.ik.solver.name()
    };
    // The viewer first: a taken port ends the run before anything else started.
    let mut live = match args.live {
        Some(listen) if !args.floor => Some(crate::live::start_viewer(
            &spawner.exe,
            &files.dir,
            &files.config,
            &files.task,
            listen,
        )?),
        _ => None,
    };
    let recording = (!args.no_record && !args.floor).then(|| files.dir.join("run.mcap"));
    let recorder = match &recording {
        Some(path) => {
            let started = crate::recorder::start_recorder(
                &spawner.exe,
                &files.dir,
                &files.config,
                &files.task,
                &[files.config.clone(), files.task.clone()],
                path,
            );
            match started {
                Ok(child) => Some(child),
                Err(e) => {
                    end_observers(live.as_mut().map(|l| &mut l.child), None);
                    return Err(e);
                }
            }
        }
        None => None,
    };
    if let Some(l) = &live {
        if !args.json && !args.quiet {
            eprintln!(
                "polyarm: live view on ws://{} (Foxglove: Open connection → Foxglove WebSocket; layout tools/foxglove/polyarm-live.json)",
                l.addr
            );
        }
    }
    let here: Vec<&'static str> = Role::ALL
        .into_iter()
        .filter(|r| config.link.runs(*r) && !(external_ik && *r == Role::Ik))
        .map(Role::name)
        .collect();
    let supervisor = Supervisor::start(
        spawner,
        &here,
        config.link.linked(),
        started,
        RespawnPolicy::new(args.respawn),
    );
    let supervisor = match supervisor {
        Ok(s) => s,
        Err(e) => {
            end_observers(live.as_mut().map(|l| &mut l.child), recorder);
            return Err(e);
        }
    };
    let launched = Launched {
        started,
        recorder,
        recording,
        live,
        roles: supervisor.roles(),
        ik_name,
    };
    Ok((supervisor, launched))
}

/// What runs where: the found stages, the stack, the link, the domain and the scheduling.
pub(crate) fn announce(prepared: &Prepared, files: &RunFiles, ik_name: &str) {
    let Prepared {
        config,
        task,
        plan,
        plan_ms,
    } = prepared;
    if let Some(found) = &plan.search {
        eprintln!(
            "polyarm: planner found {} stages for {} in {plan_ms:.0} ms ({} motions checked, {} configurations queued, clearance ≥ {:.3} m); they are in {}",
            found.stages,
            task.name,
            found.checked,
            found.queued,
            found.min_clearance_m,
            files.task.display()
        );
    }
    eprintln!(
        "polyarm: {} on {} links at {} Hz with the {} IK, namespace '{}', run folder {}",
        task.name,
        config.links,
        config.rate_hz,
        ik_name,
        config.namespace,
        files.dir.display()
    );
    if config.link.linked() {
        eprintln!(
            "polyarm: this half runs {}; the other half is reached over Zenoh ({})",
            role_names(&config.link.roles, ", "),
            config
                .link
                .listen
                .iter()
                .map(|e| format!("listening on {e}"))
                .chain(
                    config
                        .link
                        .connect
                        .iter()
                        .map(|e| format!("connecting to {e}"))
                )
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if let Some(domain) = &config.link.domain {
        eprintln!("polyarm: iceoryx2 domain '{domain}' (files iox2_{domain}_…)");
    }
    eprintln!(
        "polyarm: scheduling: {}",
        bus::sched::realtime_choice(config).line
    );
}

/// Neither observer outlives a stack that did not start.
fn end_observers(viewer: Option<&mut std::process::Child>, recorder: Option<std::process::Child>) {
    if let Some(v) = viewer {
        crate::recorder::end_observer(v);
    }
    if let Some(mut r) = recorder {
        crate::recorder::end_observer(&mut r);
    }
}
