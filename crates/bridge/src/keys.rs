//! The Zenoh key expressions of a run: `fulcrum/v3/<run-id>/<config-hash>/...`.
//!
//! The run id and the config hash are in every key, so two runs, or two configs under one run id,
//! never exchange a message (Zenoh does not even route it), and the access-control list names one
//! run's keys only. `v1` is the wire version: the headers and records travel as their
//! little-endian `#[repr(C)]` bytes, and a change to any of them is a new version.
//!
//! Under the run's prefix:
//! - `up/<channel>/actor-<k>`: what actor `k` on another host sends (`rollouts`, `episodes`,
//!   `gradients`, `control`), one key per sender so the receiving side knows who sent it before it
//!   looks at the bytes;
//! - `down/params` and `down/control/<role>` (`learner`, `replay-server`, `launcher`): what the
//!   learner's host sends every actor host;
//! - `alive/<name>`: liveliness tokens of the roles a host mirrors (`learner`, `replay-server`,
//!   `actor-<k>`) and of each bridge (`bridge-<host>`);
//! - `config`: the hub's queryable for the run's resolved `config.toml`.

use ipc::names::{Role, RunId};

/// The wire version in every key: v3 since a transition record is as wide as the run's shape
/// (v2: a fixed 84-byte record with the action's log-probability), so a bridge of an older binary
/// never meets a newer one. The layouts it
/// names are pinned by a test (`the_wire_version_names_these_layouts`): a header or record that
/// changes fails it until this version is bumped.
pub const WIRE_VERSION: &str = "v3";

/// A channel that crosses from an actor's host to the learner's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Up {
    /// Transitions to the learner or the replay server.
    Rollouts,
    /// Finished episodes to the learner.
    Episodes,
    /// A3C's gradients to the learner.
    Gradients,
    /// An actor's control message (only `Ready` is taken: an actor has nothing else to say).
    Control,
}

impl Up {
    /// Every channel that crosses up, in no particular order.
    pub const ALL: [Up; 4] = [Up::Rollouts, Up::Episodes, Up::Gradients, Up::Control];

    /// The channel's segment in a key (the iceoryx2 channel's own name).
    pub fn segment(self) -> &'static str {
        match self {
            Up::Rollouts => "rollouts",
            Up::Episodes => "episodes",
            Up::Gradients => "gradients",
            Up::Control => "control",
        }
    }

    fn from_segment(s: &str) -> Option<Up> {
        Up::ALL.into_iter().find(|u| u.segment() == s)
    }
}

/// What a key received by a bridge names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Parsed {
    /// `up/<channel>/actor-<k>`.
    Up(Up, usize),
    /// `down/params`.
    Params,
    /// `down/control/<role>`.
    Control(ControlOrigin),
    /// `alive/<role>`: a role mirrored by the other side.
    Alive(Role),
    /// `alive/bridge-<host>`.
    Bridge,
}

/// Who sent a control message down: the roles of the learner's host.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ControlOrigin {
    /// The learner.
    Learner,
    /// The replay server.
    ReplayServer,
    /// The launcher (or a tool).
    Launcher,
}

impl ControlOrigin {
    /// Every origin.
    pub const ALL: [ControlOrigin; 3] = [
        ControlOrigin::Learner,
        ControlOrigin::ReplayServer,
        ControlOrigin::Launcher,
    ];

    /// The origin of a control message sent by `role` (none for an actor: its messages go up).
    pub fn of(role: ipc::control::ControlRole) -> Option<ControlOrigin> {
        use ipc::control::ControlRole;
        match role {
            ControlRole::Learner => Some(ControlOrigin::Learner),
            ControlRole::ReplayServer => Some(ControlOrigin::ReplayServer),
            ControlRole::Launcher => Some(ControlOrigin::Launcher),
            ControlRole::Actor => None,
        }
    }

    /// A small number for the origin (the index of its sender on the receiving host).
    pub fn index(self) -> usize {
        self as usize
    }

    fn segment(self) -> &'static str {
        match self {
            ControlOrigin::Learner => "learner",
            ControlOrigin::ReplayServer => "replay-server",
            ControlOrigin::Launcher => "launcher",
        }
    }
}

/// The keys of one run and config.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

impl Keys {
    /// The keys of `run` with config hash `config_hash`.
    pub fn new(run: &RunId, config_hash: u64) -> Self {
        Self {
            prefix: format!("fulcrum/{WIRE_VERSION}/{}/{config_hash:016x}", run.as_str()),
        }
    }

    /// Every key of the run: `<prefix>/**` (the access-control list allows exactly these).
    pub fn all(&self) -> String {
        format!("{}/**", self.prefix)
    }

    /// What actor `k` sends on `up`.
    pub fn up(&self, up: Up, actor: usize) -> String {
        format!("{}/up/{}/actor-{actor}", self.prefix, up.segment())
    }

    /// Everything sent up.
    pub fn all_up(&self) -> String {
        format!("{}/up/**", self.prefix)
    }

    /// The learner's params.
    pub fn params(&self) -> String {
        format!("{}/down/params", self.prefix)
    }

    /// Control messages of `origin`.
    pub fn control(&self, origin: ControlOrigin) -> String {
        format!("{}/down/control/{}", self.prefix, origin.segment())
    }

    /// Everything sent down.
    pub fn all_down(&self) -> String {
        format!("{}/down/**", self.prefix)
    }

    /// The liveliness token of `role` (mirrored by the other side).
    pub fn alive(&self, role: Role) -> String {
        format!("{}/alive/{}", self.prefix, role.name())
    }

    /// The liveliness token of the bridge of `host`.
    pub fn bridge_alive(&self, host: &str) -> String {
        format!("{}/alive/bridge-{host}", self.prefix)
    }

    /// Every liveliness token of the run.
    pub fn all_alive(&self) -> String {
        format!("{}/alive/*", self.prefix)
    }

    /// The hub's queryable for the run's config.
    pub fn config(&self) -> String {
        format!("{}/config", self.prefix)
    }

    /// What `key` names, if it is one of this run's keys (another run's or a malformed key is
    /// `None`: the message is dropped and counted).
    pub fn parse(&self, key: &str) -> Option<Parsed> {
        let rest = key.strip_prefix(&self.prefix)?.strip_prefix('/')?;
        let parts: Vec<&str> = rest.split('/').collect();
        match parts.as_slice() {
            ["up", channel, actor] => {
                let up = Up::from_segment(channel)?;
                match Role::from_name(actor)? {
                    Role::Actor(k) => Some(Parsed::Up(up, k)),
                    _ => None,
                }
            }
            ["down", "params"] => Some(Parsed::Params),
            ["down", "control", origin] => ControlOrigin::ALL
                .into_iter()
                .find(|o| o.segment() == *origin)
                .map(Parsed::Control),
            ["alive", name] if name.starts_with("bridge-") => Some(Parsed::Bridge),
            ["alive", name] => Role::from_name(name).map(Parsed::Alive),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    /// Every type whose bytes cross, as `name size [field@offset ...]`.
    fn crossing_layouts() -> String {
        use ipc::control::ControlHeader;
        use ipc::episodes::{EpisodeEntry, EpisodesHeader};
        use ipc::gradients::GradientHeader;
        use ipc::params::ParamsHeader;
        use ipc::record::{ActionValue, ActionWords, Fields, RecordShape};
        use ipc::rollouts::RolloutHeader;
        macro_rules! layout {
            ($t:ident { $($f:ident),* }) => {
                format!(
                    "{} {} [{}]",
                    stringify!($t),
                    size_of::<$t>(),
                    [$(format!("{}@{}", stringify!($f), std::mem::offset_of!($t, $f))),*].join(" ")
                )
            };
        }
        [
            layout!(RolloutHeader {
                config_hash,
                params_version,
                seq,
                incarnation,
                actor_idx,
                n_envs,
                n_records,
                layout
            }),
            {
                // A record's layout is its words' order: one record of a shape with two
                // observation values and an index, as hex words.
                let shape = RecordShape {
                    obs_dim: 2,
                    action: ActionWords::Index { n: 3 },
                };
                let mut words = vec![0; shape.words()];
                shape.write(
                    &Fields {
                        obs: &[1.0, 2.0],
                        next_obs: &[3.0, 4.0],
                        reward: 5.0,
                        log_prob: -6.0,
                        discount: 0.5,
                        episode_end: true,
                        action: ActionValue::Index(2),
                    },
                    &mut words,
                );
                let hex: Vec<String> = words.iter().map(|w| format!("{w:x}")).collect();
                format!("record {} [{}]", shape.bytes(), hex.join(" "))
            },
            layout!(EpisodesHeader {
                config_hash,
                rollout_seq,
                incarnation,
                actor_idx,
                n_entries
            }),
            layout!(EpisodeEntry {
                episode_return,
                length,
                env_idx,
                reserved,
                params_version,
                actor_env_steps
            }),
            layout!(GradientHeader {
                config_hash,
                layout_hash,
                params_version,
                seq,
                incarnation,
                n_params,
                actor_idx,
                n_transitions,
                policy_loss,
                value_loss,
                entropy,
                reserved
            }),
            layout!(ControlHeader {
                config_hash,
                kind,
                role,
                index,
                reserved
            }),
            layout!(ParamsHeader {
                config_hash,
                layout_hash,
                params_version,
                n_params,
                acked,
                run_env_steps,
                generation,
                actors_seen
            }),
        ]
        .join("\n")
    }

    /// A header or record whose layout changes (a field added, removed, moved or resized) fails
    /// here: bump [`WIRE_VERSION`], then pin the new layouts under it.
    #[test]
    fn the_wire_version_names_these_layouts() {
        let pinned = [
            "RolloutHeader 48 [config_hash@0 params_version@8 seq@16 incarnation@24 actor_idx@32 n_envs@36 n_records@40 layout@44]",
            "record 36 [3f800000 40000000 40400000 40800000 40a00000 c0c00000 3f000000 1 2]",
            "EpisodesHeader 32 [config_hash@0 rollout_seq@8 incarnation@16 actor_idx@24 n_entries@28]",
            "EpisodeEntry 32 [episode_return@0 length@4 env_idx@8 reserved@12 params_version@16 actor_env_steps@24]",
            "GradientHeader 72 [config_hash@0 layout_hash@8 params_version@16 seq@24 incarnation@32 n_params@40 actor_idx@48 n_transitions@52 policy_loss@56 value_loss@60 entropy@64 reserved@68]",
            "ControlHeader 24 [config_hash@0 kind@8 role@12 index@16 reserved@20]",
            "ParamsHeader 64 [config_hash@0 layout_hash@8 params_version@16 n_params@24 acked@32 run_env_steps@40 generation@48 actors_seen@56]",
        ]
        .join("\n");
        assert_eq!(
            (WIRE_VERSION, crossing_layouts().as_str()),
            ("v3", pinned.as_str()),
            "a crossing layout changed: bump WIRE_VERSION and pin the new layouts"
        );
    }

    use super::*;

    #[test]
    fn every_key_parses_back_and_other_runs_and_shapes_do_not() {
        let run = RunId::new("r0123").expect("valid");
        let keys = Keys::new(&run, 0xabc);
        assert_eq!(
            keys.params(),
            "fulcrum/v3/r0123/0000000000000abc/down/params"
        );
        for up in Up::ALL {
            for k in [0, 7, 255] {
                assert_eq!(keys.parse(&keys.up(up, k)), Some(Parsed::Up(up, k)));
            }
        }
        assert_eq!(keys.parse(&keys.params()), Some(Parsed::Params));
        for origin in ControlOrigin::ALL {
            assert_eq!(
                keys.parse(&keys.control(origin)),
                Some(Parsed::Control(origin))
            );
        }
        for role in [Role::Learner, Role::ReplayServer, Role::Actor(3)] {
            assert_eq!(keys.parse(&keys.alive(role)), Some(Parsed::Alive(role)));
        }
        assert_eq!(keys.parse(&keys.bridge_alive("b")), Some(Parsed::Bridge));
        // Another config, another run, other shapes.
        let other = Keys::new(&run, 0xabd);
        assert_eq!(keys.parse(&other.params()), None);
        let other_run = Keys::new(&RunId::new("r0124").expect("valid"), 0xabc);
        assert_eq!(keys.parse(&other_run.params()), None);
        for bad in [
            "fulcrum/v3/r0123/0000000000000abc",
            "fulcrum/v3/r0123/0000000000000abc/up/rollouts",
            "fulcrum/v3/r0123/0000000000000abc/up/rollouts/actor-01",
            "fulcrum/v3/r0123/0000000000000abc/up/rollouts/learner",
            "fulcrum/v3/r0123/0000000000000abc/up/params/actor-1",
            "fulcrum/v3/r0123/0000000000000abc/down/control/actor-1",
            "fulcrum/v3/r0123/0000000000000abc/down/params/x",
            "fulcrum/v3/r0123/0000000000000abcd/down/params",
            // The wires before: without the log-probability, and with fixed 84-byte records.
            "fulcrum/v1/r0123/0000000000000abc/down/params",
            "fulcrum/v2/r0123/0000000000000abc/down/params",
        ] {
            assert_eq!(keys.parse(bad), None, "{bad}");
        }
    }
}
