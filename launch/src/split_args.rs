//! `polyarm run`'s flags for one half of a stack split over two hosts, and
//! the `link.*` config overrides they stand for. Every combination that
//! cannot run is refused here, in one line, before anything starts.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

/// The carrier between the two halves of a split stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LinkChoice {
    Zenoh,
}

#[derive(Debug, Default, clap::Args)]
pub struct SplitArgs {
    /// Run only these roles, one half of a stack split over two hosts, e.g.
    /// `--only arm_sim,safety` on the arm's host and `--only planner,ik` on
    /// the other; needs `--link`. Each half judges what it runs.
    #[arg(long, value_delimiter = ',', value_name = "ROLES")]
    pub only: Vec<String>,
    /// How this half reaches the other: `zenoh` (the iceoryx2 tunnel, run by
    /// `polyarm-link`, built with `cargo build --release -p polyarm-link`).
    #[arg(long, value_enum)]
    pub link: Option<LinkChoice>,
    /// Zenoh endpoint this half listens on, e.g. `tcp/10.0.0.1:7447` (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh endpoint of the other half, e.g. `tcp/10.0.0.1:7447` (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// This half's iceoryx2 domain (`link.domain`): both halves on one
    /// machine, each with its own, share no file and talk only over the link.
    #[arg(long, value_name = "NAME")]
    pub domain: Option<String>,
}

impl SplitArgs {
    /// The config overrides these flags mean (none for a whole stack).
    /// `config` is the `--config` file, which may hold the endpoints itself.
    ///
    /// # Errors
    /// A combination that cannot run, said in one line.
    pub fn overrides(&self, config: Option<&Path>) -> anyhow::Result<Vec<String>> {
        let quoted = |v: &[String]| {
            let items: Vec<String> = v.iter().map(|x| format!("{:?}", x.trim())).collect();
            format!("[{}]", items.join(", "))
        };
        let no_endpoint = self.listen.is_empty() && self.connect.is_empty();
        let mut overrides = Vec::new();
        match (self.link, self.only.is_empty()) {
            (Some(LinkChoice::Zenoh), false) => {
                let in_config = config
                    .and_then(|p| std::fs::read_to_string(p).ok())
                    .is_some_and(|t| t.contains("listen") || t.contains("connect"));
                if no_endpoint && !in_config {
                    bail!("--link zenoh needs an endpoint: --listen tcp/ADDRESS:PORT on one half, --connect tcp/ADDRESS:PORT on the other");
                }
                overrides.push("link.carrier=\"zenoh\"".into());
                overrides.push(format!("link.roles={}", quoted(&self.only)));
                if !self.listen.is_empty() {
                    overrides.push(format!("link.listen={}", quoted(&self.listen)));
                }
                if !self.connect.is_empty() {
                    overrides.push(format!("link.connect={}", quoted(&self.connect)));
                }
            }
            (Some(_), true) => bail!("--link joins one half of a stack to the other: say which roles run here with --only, e.g. --only arm_sim,safety"),
            (None, false) => bail!("--only runs part of the stack: the rest needs --link zenoh and --listen or --connect to reach it"),
            (None, true) if !no_endpoint || self.domain.is_some() => {
                bail!("--listen, --connect and --domain need --link zenoh and --only")
            }
            (None, true) => {}
        }
        if let Some(domain) = &self.domain {
            overrides.push(format!("link.domain={domain:?}"));
        }
        Ok(overrides)
    }
}

/// The link process, beside the `polyarm` binary.
///
/// # Errors
/// When it is not built, saying how to build it.
pub fn link_exe() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the polyarm binary")?;
    let link = exe.with_file_name("polyarm-link");
    if !link.is_file() {
        bail!(
            "{} is not built: `cargo build --release -p polyarm-link` builds it (it carries Zenoh; the stack on one host does not need it)",
            link.display()
        );
    }
    Ok(link)
}
