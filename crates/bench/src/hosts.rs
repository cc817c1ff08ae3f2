//! Two simulated machines on one: network namespaces joined by a veth pair, each with a private
//! `/dev/shm` and iceoryx2 root (MULTIHOST-NOTES.md §4), for `bench bridge` and the multi-host
//! tests. Only addresses inside the namespaces are used (10.99.N.0/24). Needs root; without it,
//! [`Hosts::new`] fails saying why. Everything made is removed when [`Hosts`] is dropped (its
//! processes killed, its namespaces deleted, and with them the veth pair).

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};

fn run(cmd: &mut Command) -> anyhow::Result<()> {
    let out = cmd.output().with_context(|| format!("running {cmd:?}"))?;
    if !out.status.success() {
        bail!(
            "{cmd:?} failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(())
}

/// One simulated machine: a network namespace, and a process holding its own mount namespace
/// (private `/dev/shm` and `/tmp/iceoryx2`) that every process of the host enters.
#[derive(Debug)]
pub struct Host {
    /// The network namespace.
    pub netns: String,
    /// Its end of the veth pair.
    pub device: String,
    /// Its address (10.99.N.1 or .2).
    pub address: String,
    holder: Child,
    children: Vec<(String, Child)>,
    logs: PathBuf,
    /// Variables set in the environment of every process [`Host::spawn`] starts.
    env: Vec<(String, String)>,
}

impl Host {
    /// `program` as a command run on this host (in its network and mount namespaces).
    pub fn enter(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut cmd = Command::new("nsenter");
        cmd.arg(format!("--target={}", self.holder.id()))
            .args(["--mount", "--net", "--"])
            .arg(program);
        cmd
    }

    /// Sets `key=value` in the environment of the processes started on this host from now on.
    pub fn set_env(&mut self, key: &str, value: &str) {
        self.env.push((key.to_owned(), value.to_owned()));
    }

    /// Starts `program args` on this host as `name`, its output in `LOGS/<name>.log`.
    pub fn spawn(
        &mut self,
        name: &str,
        program: &Path,
        args: &[&str],
        log_level: &str,
    ) -> anyhow::Result<()> {
        let path = self.logs.join(format!("{name}.log"));
        let log =
            fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        let child = self
            .enter(program)
            .args(args)
            .env("RUST_LOG", log_level)
            .envs(self.env.iter().map(|(k, v)| (k, v)))
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .context("starting nsenter")?;
        self.children.push((name.to_owned(), child));
        Ok(())
    }

    /// How `name` ended, or `None` while it runs.
    pub fn try_wait(&mut self, name: &str) -> anyhow::Result<Option<ExitStatus>> {
        match self.children.iter_mut().find(|(n, _)| n == name) {
            Some((_, child)) => Ok(child.try_wait()?),
            None => bail!("no process {name} on {}", self.netns),
        }
    }

    /// What `name` has logged so far.
    pub fn log(&self, name: &str) -> String {
        fs::read_to_string(self.logs.join(format!("{name}.log"))).unwrap_or_default()
    }

    /// Waits for `name` to exit (at most `limit`) and returns how.
    pub fn wait(&mut self, name: &str, limit: Duration) -> anyhow::Result<ExitStatus> {
        let start = Instant::now();
        let Some(i) = self.children.iter().position(|(n, _)| n == name) else {
            bail!("no process {name} on {}", self.netns);
        };
        loop {
            if let Some(status) = self.children[i].1.try_wait()? {
                return Ok(status);
            }
            if start.elapsed() > limit {
                bail!(
                    "{name} on {} still running after {limit:?}; its log:\n{}",
                    self.netns,
                    self.log(name)
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Waits until `name`'s log says `what` (at most `limit`).
    pub fn wait_for_log(&self, name: &str, what: &str, limit: Duration) -> anyhow::Result<()> {
        let start = Instant::now();
        while !self.log(name).contains(what) {
            if start.elapsed() > limit {
                bail!(
                    "{name} on {} never said {what:?} in {limit:?}; its log:\n{}",
                    self.netns,
                    self.log(name)
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        Ok(())
    }

    /// Sends SIGINT to `name`, as Ctrl-C would (nsenter execs the program: the child is it).
    pub fn interrupt(&self, name: &str) -> anyhow::Result<()> {
        let Some((_, child)) = self.children.iter().find(|(n, _)| n == name) else {
            bail!("no process {name} on {}", self.netns);
        };
        // SAFETY: kill(2) on a child this host started and has not waited for.
        if unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) } != 0 {
            bail!(
                "cannot interrupt {name}: {}",
                std::io::Error::last_os_error()
            );
        }
        Ok(())
    }

    /// SIGKILLs every process this host started, and forgets them (their names can be used
    /// again).
    pub fn kill_all(&mut self) {
        for (_, mut child) in self.children.drain(..) {
            let _ = child.kill();
            let _ = child.wait();
        }
    }

    /// The files in this host's shared memory and iceoryx2 root, space-separated.
    pub fn shared_memory_files(&self) -> anyhow::Result<String> {
        let out = self
            .enter("ls")
            .args(["-A", "/dev/shm", "/tmp/iceoryx2"])
            .output()
            .context("running ls")?;
        Ok(String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter(|l| !l.is_empty() && !l.ends_with(':') && *l != "services" && *l != "nodes")
            .collect::<Vec<_>>()
            .join(" "))
    }
}

/// Two hosts joined by a veth pair: `a` (10.99.N.1) and `b` (10.99.N.2).
#[derive(Debug)]
pub struct Hosts {
    /// The first host.
    pub a: Host,
    /// The second host.
    pub b: Host,
}

/// How long a host may take to come up.
const UP_LIMIT: Duration = Duration::from_secs(120);

impl Hosts {
    /// Makes two hosts on subnet `n` (1 to 254: each set of hosts at once needs its own), with
    /// their processes' logs under `logs/a` and `logs/b`.
    pub fn new(n: u8, logs: &Path) -> anyhow::Result<Hosts> {
        let tag = format!("{}{n}", std::process::id() % 100_000);
        let (ns_a, ns_b) = (format!("fzt{tag}a"), format!("fzt{tag}b"));
        let (va, vb) = (format!("fzv{tag}a"), format!("fzv{tag}b"));
        let made = Command::new("ip")
            .args(["netns", "add", &ns_a])
            .output()
            .context("running ip (iproute2)")?;
        if !made.status.success() {
            bail!(
                "two simulated hosts need root, to create network namespaces (ip netns add failed: {})",
                String::from_utf8_lossy(&made.stderr).trim()
            );
        }
        // From here on, whatever fails, the namespaces made so far are deleted.
        let mut made = Made(vec![ns_a.clone()]);
        run(Command::new("ip").args(["netns", "add", &ns_b]))?;
        made.0.push(ns_b.clone());
        run(Command::new("ip").args(["link", "add", &va, "type", "veth", "peer", "name", &vb]))?;
        run(Command::new("ip").args(["link", "set", &va, "netns", &ns_a]))?;
        run(Command::new("ip").args(["link", "set", &vb, "netns", &ns_b]))?;
        let (addr_a, addr_b) = (format!("10.99.{n}.1"), format!("10.99.{n}.2"));
        for (ns, dev, addr) in [(&ns_a, &va, &addr_a), (&ns_b, &vb, &addr_b)] {
            run(Command::new("ip").args([
                "-n",
                ns,
                "addr",
                "add",
                &format!("{addr}/24"),
                "dev",
                dev,
            ]))?;
            run(Command::new("ip").args(["-n", ns, "link", "set", dev, "up"]))?;
            run(Command::new("ip").args(["-n", ns, "link", "set", "lo", "up"]))?;
        }
        let a = host(&ns_a, &va, addr_a, logs.join("a"))?;
        let b = host(&ns_b, &vb, addr_b, logs.join("b"))?;
        made.0.clear();
        Ok(Hosts { a, b })
    }
}

/// Namespaces to delete if [`Hosts::new`] fails half-way.
struct Made(Vec<String>);

impl Drop for Made {
    fn drop(&mut self) {
        for ns in &self.0 {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
    }
}

fn host(netns: &str, device: &str, address: String, logs: PathBuf) -> anyhow::Result<Host> {
    let holder = Command::new("ip")
        .args([
            "netns",
            "exec",
            netns,
            "unshare",
            "--mount",
            "--propagation",
            "private",
        ])
        .args([
            "sh",
            "-c",
            "mount -t tmpfs -o size=64m,mode=1777 tmpfs /dev/shm && \
             mkdir -p /tmp/iceoryx2 && \
             mount -t tmpfs -o size=16m,mode=1777 tmpfs /tmp/iceoryx2 && \
             touch /dev/shm/.ready && exec sleep 100000",
        ])
        .stdin(Stdio::null())
        .spawn()
        .context("starting the host's holder (ip netns exec ... unshare)")?;
    fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let mut h = Host {
        netns: netns.to_owned(),
        device: device.to_owned(),
        address,
        holder,
        children: Vec::new(),
        env: Vec::new(),
        logs,
    };
    // Ready once its shared memory is its own.
    let start = Instant::now();
    while !h
        .enter("test")
        .args(["-e", "/dev/shm/.ready"])
        .status()
        .is_ok_and(|s| s.success())
    {
        if start.elapsed() > UP_LIMIT || h.holder.try_wait()?.is_some() {
            let _ = h.holder.kill();
            bail!("host {netns} never came up (mounting its private /dev/shm failed?)");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    run(h.enter("rm").arg("/dev/shm/.ready"))?;
    Ok(h)
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for host in [&mut self.a, &mut self.b] {
            host.kill_all();
            let _ = host.holder.kill();
            let _ = host.holder.wait();
            // Deleting the namespace deletes its end of the veth pair, and with it the other.
            let _ = Command::new("ip")
                .args(["netns", "del", &host.netns])
                .status();
        }
    }
}
