//! Every iceoryx2 name of a run, built in one place from its run id.
//!
//! Services are `fulcrum/<run-id>/params`, `.../rollouts`, `.../gradients`, `.../episodes`,
//! `.../replay/sample`, `.../replay/priorities`, `.../control`. Each run also gets its own iceoryx2
//! config prefix (`fulcrum_<run-id>_`), so two runs never meet even in their shared-memory files,
//! and every process of a run passes the same explicit config (no config file is looked up).

use iceoryx2::prelude::*;

/// Longest run id: the shared-memory file names built from it must fit in 255 bytes.
pub const MAX_RUN_ID_LEN: usize = 48;

/// A validated run id: 1 to 48 characters of `[A-Za-z0-9-]` (no `_`, so the file prefix
/// `fulcrum_<run-id>_` names exactly one run).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunId(String);

/// Why a run id is not usable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RunIdError {
    /// Empty or longer than [`MAX_RUN_ID_LEN`].
    #[error("run id {0:?} must be 1 to {MAX_RUN_ID_LEN} characters long")]
    Length(String),
    /// A character outside `[A-Za-z0-9-]`.
    #[error("run id {0:?} may only contain letters, digits and '-'")]
    Character(String),
}

impl RunId {
    /// Checks `id`.
    pub fn new(id: &str) -> Result<Self, RunIdError> {
        if id.is_empty() || id.len() > MAX_RUN_ID_LEN {
            return Err(RunIdError::Length(id.to_owned()));
        }
        if !id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-') {
            return Err(RunIdError::Character(id.to_owned()));
        }
        Ok(Self(id.to_owned()))
    }

    /// The id.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// A name that could not be made into an iceoryx2 name (cannot happen for a valid run id).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("not a valid iceoryx2 name: {0}")]
pub struct NameError(pub String);

impl From<NameError> for crate::error::PortError {
    fn from(e: NameError) -> Self {
        crate::error::PortError::new("naming a service", e)
    }
}

/// `fulcrum/<run-id>/<suffix>`: a service of the run. Every channel names its own suffix
/// ([`crate::channel::Channel::SERVICE`]): `params`, `rollouts`, `gradients`, `episodes`,
/// `replay/priorities`, `control`; and [`REPLAY_SAMPLE`], [`wake`].
pub fn service(run: &RunId, suffix: &str) -> Result<ServiceName, NameError> {
    let name = format!("fulcrum/{}/{suffix}", run.as_str());
    ServiceName::new(&name).map_err(|_| NameError(name))
}

/// The learner's sample requests to the replay server (request-response, not a [`Channel`]).
///
/// [`Channel`]: crate::channel::Channel
pub const REPLAY_SAMPLE: &str = "replay/sample";

/// Most actors a run can have.
pub const MAX_ACTORS: usize = 256;

/// Ports a service of a run with `n_actors` actors needs on one side: every actor, the learner,
/// the replay server, and room for a restarted role and a tool. Services are sized by the run so
/// their shared-memory segments stay small.
pub fn max_roles(n_actors: usize) -> usize {
    n_actors + 4
}

/// A role of a run: the one place its node name and inbox are decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    /// The learner (the run's owner).
    Learner,
    /// The replay server (DQN family).
    ReplayServer,
    /// Actor `k`.
    Actor(usize),
}

impl Role {
    /// The role's name: its iceoryx2 node name, and the name of its log (`learner`,
    /// `replay-server`, `actor-3`).
    pub fn name(self) -> String {
        match self {
            Role::Learner => "learner".into(),
            Role::ReplayServer => "replay-server".into(),
            Role::Actor(k) => format!("actor-{k}"),
        }
    }

    /// The role named `name` (as [`Role::name`] writes it).
    pub fn from_name(name: &str) -> Option<Role> {
        match name {
            "learner" => Some(Role::Learner),
            "replay-server" => Some(Role::ReplayServer),
            _ => {
                let k = name.strip_prefix("actor-")?;
                // No sign, no leading zero: exactly what `name` writes.
                let canonical =
                    k.bytes().all(|b| b.is_ascii_digit()) && (k == "0" || !k.starts_with('0'));
                canonical.then(|| k.parse().ok().map(Role::Actor)).flatten()
            }
        }
    }

    /// The inbox the role blocks on.
    pub fn inbox(self) -> InboxName {
        match self {
            Role::Learner => InboxName::Learner,
            Role::ReplayServer => InboxName::ReplayServer,
            Role::Actor(_) => InboxName::Actors,
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

/// The roles that receive messages, each with one inbox to wait on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InboxName {
    /// The learner (rollouts, gradients, episodes, replay responses, control).
    Learner,
    /// The replay server (rollouts, sample requests, priorities, control).
    ReplayServer,
    /// Every actor (params, control).
    Actors,
}

/// `fulcrum/<run-id>/wake/<inbox>`: the event service a role blocks on.
pub fn wake(run: &RunId, inbox: InboxName) -> Result<ServiceName, NameError> {
    service(
        run,
        match inbox {
            InboxName::Learner => "wake/learner",
            InboxName::ReplayServer => "wake/replay-server",
            InboxName::Actors => "wake/actors",
        },
    )
}

/// The shared-memory file prefix of a run's iceoryx2 resources.
pub fn prefix(run: &RunId) -> String {
    format!("fulcrum_{}_", run.as_str())
}

/// The iceoryx2 config of a run: defaults, with the run's own prefix.
pub fn config(run: &RunId) -> Result<Config, NameError> {
    let mut config = Config::default();
    let prefix = prefix(run);
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|_| NameError(prefix))?;
    Ok(config)
}

/// The iceoryx2 node a role opens its ports on (one per role; a process may hold several).
pub type RoleNode = Node<ipc::Service>;

/// The node of `role` in the run (named after it: `learner`, `actor-3`), with iceoryx2's signal
/// handling off (the launcher handles signals).
pub fn node(run: &RunId, role: Role) -> Result<RoleNode, crate::error::PortError> {
    build_node(run, Some(&role.name()))
}

/// The node name of a bridge ([`bridge_node`]).
pub const BRIDGE: &str = "bridge";

/// The node of a bridge to other hosts (named `bridge`: no role, but the learner's stop waits
/// for it to leave like any named node).
pub fn bridge_node(run: &RunId) -> Result<RoleNode, crate::error::PortError> {
    build_node(run, Some(BRIDGE))
}

/// A node of the run that is no role of it (a tool; a test playing an intruder): unnamed, so no
/// role's liveness check mistakes it for a role.
pub fn tool_node(run: &RunId) -> Result<RoleNode, crate::error::PortError> {
    build_node(run, None)
}

fn build_node(run: &RunId, name: Option<&str>) -> Result<RoleNode, crate::error::PortError> {
    let config = config(run)?;
    let mut builder = NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled);
    if let Some(node_name) = name.and_then(|n| NodeName::new(n).ok()) {
        builder = builder.name(&node_name);
    }
    let what = name.unwrap_or("of a tool");
    builder
        .create::<ipc::Service>()
        .map_err(|e| crate::error::PortError::new(format!("creating the iceoryx2 node {what}"), e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn role_names_round_trip_and_nothing_else_parses() {
        for role in [
            Role::Learner,
            Role::ReplayServer,
            Role::Actor(0),
            Role::Actor(17),
        ] {
            assert_eq!(Role::from_name(&role.name()), Some(role));
        }
        for name in [
            "", "actor-", "actor-01", "actor--1", "actor-x", "Learner", "launcher",
        ] {
            assert_eq!(Role::from_name(name), None, "{name}");
        }
        assert_eq!(Role::Actor(3).inbox(), InboxName::Actors);
    }

    #[test]
    fn run_ids_are_checked_and_names_are_built_from_them() {
        assert!(RunId::new("run-1a").is_ok());
        assert!(matches!(RunId::new("run_1"), Err(RunIdError::Character(_))));
        assert!(matches!(RunId::new(""), Err(RunIdError::Length(_))));
        assert!(matches!(
            RunId::new(&"x".repeat(49)),
            Err(RunIdError::Length(_))
        ));
        assert!(matches!(RunId::new("a/b"), Err(RunIdError::Character(_))));
        let run = RunId::new("r7").expect("valid");
        assert_eq!(
            service(&run, "params").expect("name").as_str(),
            "fulcrum/r7/params"
        );
        assert_eq!(
            service(&run, REPLAY_SAMPLE).expect("name").as_str(),
            "fulcrum/r7/replay/sample"
        );
        assert_eq!(
            config(&run).expect("config").global.prefix.as_bytes(),
            b"fulcrum_r7_"
        );
    }
}
