//! `fulcrum export` and `fulcrum render`: what a user takes out of a run — a policy for another
//! runtime, and a picture of it playing.

use std::path::Path;

use anyhow::{Context, bail};
use rundir::snapshot::Policy;

/// `--format` of `fulcrum export`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// The trunk and the acting head as an ONNX model (opset 13): input `obs`, outputs
    /// `q_values` or `logits` and the greedy `action`.
    Onnx,
    /// Every layer's raw weights, named and shaped as PyTorch's `nn.Linear` holds them.
    Safetensors,
}

impl Format {
    /// The name `--format` takes, and the file extension.
    pub fn name(self) -> &'static str {
        match self {
            Format::Onnx => "onnx",
            Format::Safetensors => "safetensors",
        }
    }

    /// The format `--out`'s extension names, if it names one.
    pub fn of_path(out: &Path) -> Option<Format> {
        match out.extension()?.to_str()? {
            "onnx" => Some(Format::Onnx),
            "safetensors" => Some(Format::Safetensors),
            _ => None,
        }
    }

    /// The format of an export to `out`: `--format` when given, else the extension's; a
    /// `--format` that contradicts the extension, or neither, is refused (a file whose name
    /// says one format and holds another would mislead every tool that opens it).
    pub fn resolve(given: Option<Format>, out: &Path) -> anyhow::Result<Format> {
        match (given, Format::of_path(out)) {
            (Some(f), Some(named)) if f != named => bail!(
                "--format {} but --out {} names a .{} file: give them one format (or drop --format)",
                f.name(),
                out.display(),
                named.name()
            ),
            (Some(f), _) | (None, Some(f)) => Ok(f),
            (None, None) => bail!(
                "cannot tell the format of --out {}: name it .onnx or .safetensors, or give --format",
                out.display()
            ),
        }
    }
}

/// Writes `bytes` to `out`, which must not exist (nothing is overwritten, even by a race):
/// written whole beside it, then linked to its name, which fails if the name exists.
fn write_new(out: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let exists = || {
        anyhow::anyhow!(
            "{} exists: give another --out or remove it first (nothing is overwritten)",
            out.display()
        )
    };
    if out.exists() {
        return Err(exists());
    }
    let name = out
        .file_name()
        .with_context(|| format!("--out {} names no file", out.display()))?;
    let tmp = out.with_file_name(format!(
        ".{}.{}.tmp",
        name.to_string_lossy(),
        std::process::id()
    ));
    rundir::run_dir::write_atomic(&tmp, bytes)
        .with_context(|| format!("writing {}", out.display()))?;
    let linked = std::fs::hard_link(&tmp, out);
    let _ = std::fs::remove_file(&tmp);
    match linked {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Err(exists()),
        Err(e) => Err(e).with_context(|| format!("writing {}", out.display())),
    }
}

/// What trained the policy, for a file's own description.
fn provenance(policy: &Policy) -> String {
    let c = &policy.config;
    format!(
        "fulcrum {} policy: {} preset, hidden {}, seed {}, params version {} ({})",
        c.algo.name(),
        c.preset.name(),
        c.hidden,
        c.seed,
        policy.snapshot.params_version,
        policy.file_name()
    )
}

/// `fulcrum export TARGET --format F --out FILE`.
pub fn export(target: &Path, final_params: bool, format: Format, out: &Path) -> anyhow::Result<()> {
    let policy = Policy::load(target, final_params)?;
    // `Policy::load` checked that the snapshot holds the network its run's config describes.
    let net = policy.config.network();
    let params = &policy.snapshot.params;
    let bytes = match format {
        Format::Onnx => match policy.config.env.action_space() {
            envs::ActionSpace::Box(b) => {
                interop::onnx::continuous_model(net, params, &provenance(&policy), b.low, b.high)?
            }
            envs::ActionSpace::Discrete(_) => {
                interop::onnx::model(net, params, &provenance(&policy))?
            }
        },
        Format::Safetensors => {
            let heads: Vec<String> = (0..net.n_heads())
                .map(|h| format!("{:?}", net.head_kind(h)))
                .collect();
            interop::safetensors::file(
                net,
                params,
                &[
                    ("description", provenance(&policy)),
                    ("heads", heads.join("; ")),
                    (
                        "layout",
                        "head.0 is the acting head; ReLU after every layer but each head's last"
                            .to_owned(),
                    ),
                ],
            )?
        }
    };
    write_new(out, &bytes)?;
    let what = match format {
        Format::Onnx => match policy.config.env.action_space() {
            envs::ActionSpace::Box(b) => format!(
                "ONNX opset {}: input {} [batch, {}] float32, outputs {} [batch, {dim}] and {} [batch, {dim}] float32 ({})",
                interop::onnx::OPSET,
                interop::onnx::INPUT,
                net.spec().n_inputs,
                interop::onnx::MEAN,
                interop::onnx::ACTION,
                if interop::onnx::is_clipped(net.head_kind(0)) {
                    "the mean, clipped to the env's bounds"
                } else {
                    "tanh of the mean, scaled to the env's bounds"
                },
                dim = b.dim()
            ),
            envs::ActionSpace::Discrete(_) => format!(
                "ONNX opset {}: input {} [batch, {}] float32, outputs {} [batch, {}] and {} [batch] int64",
                interop::onnx::OPSET,
                interop::onnx::INPUT,
                net.spec().n_inputs,
                interop::onnx::output_name(net.head_kind(0)).unwrap_or("?"),
                net.head_kind(0).output_len(),
                interop::onnx::ACTION
            ),
        },
        Format::Safetensors => format!("safetensors, {} layers", net.layers().count()),
    };
    roles::say!(
        "exported {} to {} ({what}, {} bytes)",
        provenance(&policy),
        out.display(),
        bytes.len()
    );
    Ok(())
}

/// What `fulcrum render` plays.
#[derive(Debug, Clone, Copy)]
pub struct RenderOptions {
    /// `env.reset(seed=...)` of the first episode (the others continue its stream).
    pub seed: u64,
    /// Episodes, one after the other.
    pub episodes: u32,
    /// Steps of an episode at most.
    pub max_steps: u32,
}

/// `fulcrum render TARGET --out FILE.gif`.
pub fn render(
    target: &Path,
    final_params: bool,
    opts: RenderOptions,
    out: &Path,
) -> anyhow::Result<()> {
    if out.extension().and_then(|e| e.to_str()) != Some("gif") {
        bail!(
            "--out {}: render writes an animated GIF; name it *.gif",
            out.display()
        );
    }
    let policy = Policy::load(target, final_params)?;
    let env_kind = policy.config.env;
    let mut player = rl::eval::GreedyEvaluator::with_seed(&policy.config, opts.seed);
    // Reset with the seed (as `env.reset(seed=...)`); the next episodes continue its stream.
    let mut env = policy.config.env.single(opts.seed);
    if report::episode::Scene::of(env_kind, env.state()).is_none() {
        let drawn: Vec<&str> = envs::EnvKind::ALL
            .into_iter()
            .filter(|&k| report::episode::Scene::of(k, k.single(0).state()).is_some())
            .map(envs::EnvKind::name)
            .collect();
        let registered = match env_kind {
            envs::EnvKind::Registered(_) => ", an env this program registered",
            _ => "",
        };
        bail!(
            "{} trained on {}{registered}, which render cannot draw: it draws {}",
            target.display(),
            env_kind.name(),
            drawn.join(", ")
        );
    }
    let mut episodes = Vec::new();
    let mut summary = Vec::new();
    for k in 0..opts.episodes {
        if k > 0 {
            env.reset_unseeded();
        }
        let mut frames = Vec::new();
        let (total, terminated) = player.play(
            &policy.snapshot.params,
            &mut env,
            opts.max_steps,
            |state, action, total| {
                frames.push(report::episode::Frame {
                    // Proven invariant: the env's first state had a scene (checked above), and
                    // its states keep their components.
                    scene: report::episode::Scene::of(env_kind, state)
                        .expect("an env's state has its components"),
                    step: frames.len() as u32,
                    total,
                    action,
                });
            },
        );
        summary.push(format!(
            "{total} ({})",
            match (terminated, env_kind.terminates_at_goal()) {
                (true, true) => "reached the goal",
                (true, false) => "terminated",
                (false, _) => "not terminated",
            }
        ));
        episodes.push((frames, terminated));
    }
    let c = &policy.config;
    let title = format!(
        "{} h{} seed {}, params v{}, greedy",
        c.algo.name(),
        c.hidden,
        c.seed,
        policy.snapshot.params_version
    );
    let bytes = report::episode::gif(&episodes, &title)?;
    write_new(out, &bytes)?;
    let frames: usize = episodes.iter().map(|(f, _)| f.len()).sum();
    let rate = episodes
        .first()
        .and_then(|(f, _)| f.first())
        .map_or(50.0, |f| f.scene.frames_per_second());
    let rate = format!("{rate:.1}");
    let rate = rate.trim_end_matches(".0");
    roles::say!(
        "rendered {} episode{} of {} to {} ({frames} frames at {rate} per second, {} bytes): returns {}",
        opts.episodes,
        if opts.episodes == 1 { "" } else { "s" },
        provenance(&policy),
        out.display(),
        bytes.len(),
        summary.join(", ")
    );
    Ok(())
}
