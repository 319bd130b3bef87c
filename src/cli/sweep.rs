//! `crossnorm sweep`: a training, stress or phase-diagram sweep as independent tasks,
//! run on this machine or as a Slurm job array (see [`crate::sweep`] for the sweep
//! directory), and `status`, `wait`, `collect`, `task` on such a directory.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args as ClapArgs, Parser, Subcommand};

use crate::signal;
use crate::sweep::{self, slurm, Kind, Submission, SweepFile, Task, TaskState};

// Starts with a newline: a `\` line continuation would eat the first entry's indent.
const EXEC_HELP: &str = "
  --out DIR                 the sweep directory (required)
  --executor local|slurm    local: run the tasks here; slurm: submit one job array [default: local]
  --jobs N                  at most N tasks at once [default: local: the core count; slurm: no limit]
  --dry-run                 write DIR/sweep.json (and DIR/sweep.sbatch) and print what would run
  --slurm-partition P       sbatch --partition
  --slurm-time HH:MM:SS     sbatch --time
  --slurm-mem SIZE          sbatch --mem (e.g. 4G)
  --slurm-cpus N            sbatch --cpus-per-task [default: 1; tasks are single-threaded]
  --slurm-arg \"...\"         one more #SBATCH line (repeatable); each word is written quoted
A value with a control character (newline, CR, tab, ESC, ...) is refused.
Re-running the same command on DIR runs only what is not done; a different sweep on
an existing DIR is an error.";

/// The sweep's own flags of `sweep train`, before the executor options.
const TRAIN_HELP: &str = "\
crossnorm sweep train --preset A,B,... --env E1,E2,... --seeds 0-9 --steps N [any train flag] --out DIR
One training run per (preset, env, seed), in DIR/runs/PRESET__ENV__SEED; any other flag
of `crossnorm train` (--steps, --checkpoint-every, preset overrides) applies to every run.

Options:
  --preset A,B,...          presets (see `crossnorm presets`)
  --env E1,E2,...           environment ids
  --seeds SPEC              sbatch array syntax: 0-9 (inclusive), 0,3,5, or 3";

const STRESS_HELP: &str = "\
crossnorm sweep stress [every stress flag] --shards N --out DIR
The MDP indices of one `crossnorm stress` run in N shards (DIR/shards/shard-I); `sweep collect`
writes what `stress merge` writes.

Options:
  --shards N                the number of shards (at most --count)";

const PHASE_HELP: &str = "\
crossnorm sweep phase-diagram [every phase-diagram flag] --tiles N --out DIR
The β rows of one `crossnorm phase-diagram` run in N tiles (DIR/tiles/tile-I); `sweep collect`
writes the files of one run.

Options:
  --tiles N                 the number of tiles (at most the β rows of --beta)";

#[derive(ClapArgs, Debug, Clone)]
pub struct Args {
    #[command(subcommand)]
    pub command: SweepCommand,
}

#[derive(Subcommand, Debug, Clone)]
pub enum SweepCommand {
    /// Training runs: --preset A,B --env E1,E2 --seeds 0-9 --steps N [train flags] --out DIR
    /// [executor options]; `crossnorm sweep train --help` lists them.
    Train(Raw),
    /// A stress sweep in shards: [stress flags] --shards N --out DIR [executor options].
    Stress(Raw),
    /// A phase diagram in tiles of β rows: [phase-diagram flags] --tiles N --out DIR
    /// [executor options].
    PhaseDiagram(Raw),
    /// Pending / running / done / failed per task, with each failure's last log line.
    Status(DirArgs),
    /// Block until every task has ended; exit 0 only if all succeeded (1 otherwise).
    Wait(WaitArgs),
    /// Merge the finished tasks into DIR/merged (stress: what `stress merge` writes;
    /// phase-diagram: the files of one run; train: learning curves and `report`).
    Collect(DirArgs),
    /// Run task I of the sweep in DIR (what one array element runs).
    Task(TaskArgs),
}

/// Everything after `sweep KIND`, parsed by hand: the sweep's own flags are taken out,
/// every other argument goes to the task's command and is checked by its own parser.
#[derive(ClapArgs, Debug, Clone)]
#[command(disable_help_flag = true)]
pub struct Raw {
    #[arg(
        trailing_var_arg = true,
        allow_hyphen_values = true,
        value_name = "ARGS"
    )]
    pub args: Vec<String>,
}

#[derive(ClapArgs, Debug, Clone)]
pub struct DirArgs {
    /// The sweep directory.
    pub dir: PathBuf,
}

#[derive(ClapArgs, Debug, Clone)]
pub struct WaitArgs {
    /// The sweep directory.
    pub dir: PathBuf,
    /// Seconds between looks at the queue.
    #[arg(long, default_value_t = 2.0)]
    pub poll: f64,
}

#[derive(ClapArgs, Debug, Clone)]
pub struct TaskArgs {
    /// The sweep directory.
    pub dir: PathBuf,
    /// The task (array element) index.
    #[arg(long)]
    pub index: usize,
}

/// A sweep's end that is not an error of its input: `wait` with failed tasks, a local
/// sweep with failed or interrupted tasks.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct Unfinished {
    pub message: String,
    pub code: i32,
}

/// The exit code an error of this module asks for (None: the usual 2).
pub fn exit_code(err: &anyhow::Error) -> Option<i32> {
    if let Some(u) = err.downcast_ref::<Unfinished>() {
        return Some(u.code);
    }
    err.downcast_ref::<signal::Interrupted>()
        .map(|_| signal::EXIT_INTERRUPTED)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Executor {
    Local,
    Slurm,
}

/// The parsed sweep flags and what goes on to the tasks.
struct Parsed {
    out: Option<PathBuf>,
    executor: Executor,
    jobs: Option<usize>,
    dry_run: bool,
    slurm: slurm::SlurmOptions,
    /// Kind-specific flags (`--preset`, `--shards`, ...), by name.
    own: Vec<(String, String)>,
    /// Everything else, in order.
    rest: Vec<String>,
    /// The arguments without executor options (recorded in sweep.json).
    spec: Vec<String>,
}

impl Parsed {
    fn own(&self, name: &str) -> Option<&str> {
        self.own
            .iter()
            .rev()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }
}

fn positive(flag: &str, v: &str) -> Result<usize> {
    match v.parse::<usize>() {
        Ok(n) if n > 0 => Ok(n),
        _ => bail!("{flag} {v:?}: expected a positive integer"),
    }
}

/// Split `args` into the sweep's flags (executor options and `own_flags`) and the rest.
fn parse(kind: &str, args: &[String], own_flags: &[&str]) -> Result<Parsed> {
    let mut p = Parsed {
        out: None,
        executor: Executor::Local,
        jobs: None,
        dry_run: false,
        slurm: slurm::SlurmOptions {
            cpus: 1,
            ..Default::default()
        },
        own: Vec::new(),
        rest: Vec::new(),
        spec: Vec::new(),
    };
    let mut it = args.iter();
    let mut previous: Option<&str> = None;
    while let Some(a) = it.next() {
        // Every argument may end up in sweep.json, a printed command line or the batch
        // script: a control character (a newline above all) is refused, naming the flag.
        let flag = match a.split_once('=') {
            Some((n, _)) if a.starts_with("--") => n,
            _ if a.starts_with("--") => a.as_str(),
            _ => previous
                .filter(|p| p.starts_with("--"))
                .unwrap_or("argument"),
        };
        slurm::check_no_control(flag, a)?;
        previous = Some(a.as_str());
        let (name, inline) = match a.split_once('=') {
            Some((n, v)) if a.starts_with("--") => (n, Some(v.to_string())),
            _ => (a.as_str(), None),
        };
        let takes_value = [
            "--out",
            "--executor",
            "--jobs",
            "--slurm-partition",
            "--slurm-time",
            "--slurm-mem",
            "--slurm-cpus",
            "--slurm-arg",
        ]
        .contains(&name)
            || own_flags.contains(&name);
        if name == "--dry-run" {
            p.dry_run = true;
            continue;
        }
        if !takes_value {
            p.rest.push(a.clone());
            p.spec.push(a.clone());
            continue;
        }
        let value = match inline {
            Some(v) => v,
            None => it
                .next()
                .cloned()
                .with_context(|| format!("sweep {kind}: {name} needs a value"))?,
        };
        slurm::check_no_control(name, &value)?;
        match name {
            "--out" => {
                p.out = Some(PathBuf::from(&value));
            }
            "--executor" => {
                p.executor = match value.as_str() {
                    "local" => Executor::Local,
                    "slurm" => Executor::Slurm,
                    v => bail!("--executor {v:?}: unknown executor, expected local or slurm"),
                }
            }
            "--jobs" => {
                let jobs = positive("--jobs", &value)?;
                p.jobs = Some(crate::limits::at_most(
                    "--jobs",
                    jobs,
                    crate::limits::MAX_TASKS,
                )?)
            }
            "--slurm-partition" => p.slurm.partition = Some(value),
            "--slurm-time" => {
                slurm::check_time(&value)?;
                p.slurm.time = Some(value)
            }
            "--slurm-mem" => {
                slurm::check_mem(&value)?;
                p.slurm.mem = Some(value)
            }
            "--slurm-cpus" => {
                let cpus = positive("--slurm-cpus", &value)?;
                p.slurm.cpus =
                    crate::limits::at_most("--slurm-cpus", cpus, crate::limits::MAX_THREADS)?
            }
            "--slurm-arg" => p.slurm.extra.push(value),
            _ => {
                p.spec.push(format!("{name}={value}"));
                p.own.push((name.to_string(), value));
            }
        }
    }
    Ok(p)
}

/// A flag of the task command that the sweep sets itself.
fn forbid(kind: &str, rest: &[String], flags: &[(&str, &str)]) -> Result<()> {
    for a in rest {
        let name = a.split_once('=').map_or(a.as_str(), |(n, _)| n);
        if let Some((f, why)) = flags.iter().find(|(f, _)| *f == name) {
            bail!("sweep {kind}: {f} is not accepted here: {why}");
        }
    }
    Ok(())
}

/// Parse one task's arguments as the binary would (unknown flags are caught here).
fn parse_task(kind: &str, argv: &[String]) -> Result<super::Command> {
    let cli = super::Cli::try_parse_from(
        std::iter::once("crossnorm".to_string()).chain(argv.iter().cloned()),
    )
    .map_err(|e| {
        let text = e.to_string();
        let line = text.lines().next().unwrap_or("invalid arguments");
        anyhow::anyhow!("sweep {kind}: {}", line.trim_start_matches("error: "))
    })?;
    Ok(cli.command)
}

fn base_argv(kind: &str) -> Vec<String> {
    vec!["--threads".into(), "1".into(), kind.into()]
}

/// Tasks of `sweep train`, validated: every preset, override and env is checked.
fn train_tasks(p: &Parsed) -> Result<Vec<Task>> {
    forbid(
        "train",
        &p.rest,
        &[
            ("--seed", "use --seeds"),
            ("--resume", "tasks resume by themselves"),
            ("--quiet", "tasks are always quiet"),
        ],
    )?;
    let presets: Vec<&str> = p
        .own("--preset")
        .context("sweep train: --preset A,B,... is required (see `crossnorm presets`)")?
        .split(',')
        .map(str::trim)
        .collect();
    let envs: Vec<&str> = p
        .own("--env")
        .context("sweep train: --env E1,E2,... is required")?
        .split(',')
        .map(str::trim)
        .collect();
    let seeds = sweep::parse_array(
        "--seeds",
        p.own("--seeds")
            .context("sweep train: --seeds is required (0-9, 0,3,5 or 3)")?,
    )?;
    for (flag, list) in [("--preset", &presets), ("--env", &envs)] {
        if let Some(bad) = list.iter().find(|s| s.is_empty()) {
            bail!("{flag} {bad:?}: an empty name in the list");
        }
    }
    crate::limits::product_at_most(
        "--preset, --env and --seeds",
        "the sweep (presets × envs × seeds)",
        &[presets.len(), envs.len(), seeds.len()],
        crate::limits::MAX_TASKS,
    )?;
    let mut tasks = Vec::new();
    for preset in &presets {
        for env in &envs {
            for &seed in &seeds {
                let name = format!("{preset}__{}__{seed}", env.replace('/', "-"));
                let out = format!("runs/{name}");
                let mut argv = base_argv("train");
                argv.extend(
                    [
                        "--preset",
                        preset,
                        "--env",
                        env,
                        "--seed",
                        &seed.to_string(),
                    ]
                    .map(String::from),
                );
                argv.extend(p.rest.iter().cloned());
                argv.extend(["--out".to_string(), out.clone(), "--quiet".to_string()]);
                tasks.push(Task::new(tasks.len(), name, out, argv));
            }
        }
    }
    // Each distinct (preset, env) once: the same checks `crossnorm train` makes first.
    let mut checked_envs = Vec::new();
    for t in tasks.iter().step_by(seeds.len()) {
        let super::Command::Train(a) = parse_task("train", &t.argv)? else {
            unreachable!("train argv")
        };
        let preset = a.preset.as_deref().expect("set above");
        let config = a.overrides.apply(
            crate::rl::presets::preset(preset).map_err(|e| anyhow::anyhow!("--preset: {e}"))?,
        );
        config.validate()?;
        if a.steps.is_none() {
            bail!("sweep train: --steps is required");
        }
        for (flag, v) in [
            ("--checkpoint-every", a.checkpoint_every),
            ("--log-every", a.log_every),
        ] {
            if v == Some(0) {
                bail!("{flag}: value 0 is invalid, expected a positive number of steps");
            }
        }
        let env = a.env.clone().expect("set above");
        if !checked_envs.contains(&env) {
            crate::rl::train::check_env(&env, 0).with_context(|| format!("--env {env}"))?;
            checked_envs.push(env);
        }
    }
    Ok(tasks)
}

fn stress_tasks(p: &Parsed) -> Result<Vec<Task>> {
    forbid(
        "stress",
        &p.rest,
        &[
            ("--shard", "use --shards N"),
            ("--search", "a search has no shards; run several seeds"),
        ],
    )?;
    let n = positive(
        "--shards",
        p.own("--shards")
            .context("sweep stress: --shards N is required")?,
    )?;
    crate::limits::at_most("--shards", n, crate::limits::MAX_TASKS)?;
    let mut tasks = Vec::new();
    for i in 0..n {
        let out = format!("shards/shard-{i:03}");
        let mut argv = base_argv("stress");
        argv.extend(p.rest.iter().cloned());
        argv.extend([
            "--shard".into(),
            format!("{i}/{n}"),
            "--out".into(),
            out.clone(),
        ]);
        tasks.push(Task::new(i, format!("shard {i}/{n}"), out, argv));
    }
    let super::Command::Stress(a) = parse_task("stress", &tasks[0].argv)? else {
        unreachable!("stress argv")
    };
    if a.command.is_some() {
        bail!("sweep stress: `merge` is not a sweep; `sweep collect` merges");
    }
    let config = a.sweep.config()?;
    if n as u64 > config.count {
        bail!(
            "--shards {n}: more shards than the {} MDPs of --count, expected at most {}",
            config.count,
            config.count
        );
    }
    // The largest shard is what one task holds in memory.
    let largest = (0..n as u64)
        .map(|i| crate::stress::sweep::shard_range(config.count, (i, n as u64)))
        .map(|(lo, hi)| hi - lo)
        .max()
        .unwrap_or(0);
    config
        .check_values(&format!("--count {} --shards {n}", config.count), largest)
        .map_err(anyhow::Error::msg)?;
    Ok(tasks)
}

/// The value of `--problem` in `rest` and where it sits (index, inline `=` form).
fn problem_arg(rest: &[String]) -> Option<(usize, bool, String)> {
    let mut found = None;
    for (i, a) in rest.iter().enumerate() {
        if a == "--problem" {
            if let Some(v) = rest.get(i + 1) {
                found = Some((i + 1, false, v.clone()));
            }
        } else if let Some(v) = a.strip_prefix("--problem=") {
            found = Some((i, true, v.to_string()));
        }
    }
    found
}

/// Tasks of `sweep phase-diagram`, and the input file to copy into DIR/inputs (a
/// problem file, so the sweep directory stands alone).
/// An input file and the path of its copy inside the sweep directory.
type InputCopy = (PathBuf, String);

fn phase_tasks(p: &Parsed) -> Result<(Vec<Task>, Option<InputCopy>)> {
    forbid("phase-diagram", &p.rest, &[("--tile", "use --tiles N")])?;
    let n = positive(
        "--tiles",
        p.own("--tiles")
            .context("sweep phase-diagram: --tiles N is required")?,
    )?;
    crate::limits::at_most("--tiles", n, crate::limits::MAX_TASKS)?;
    let mut rest = p.rest.clone();
    let mut input = None;
    if let Some((i, inline, value)) = problem_arg(&rest) {
        if !["baird", "random-baird"].contains(&value.as_str()) {
            let src = PathBuf::from(&value);
            let name = src
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .with_context(|| format!("--problem {value}: not a file path"))?;
            let local = format!("inputs/{name}");
            rest[i] = if inline {
                format!("--problem={local}")
            } else {
                local.clone()
            };
            input = Some((src, local));
        }
    }
    // Validate with the original path (the copy does not exist yet).
    let mut check = base_argv("phase-diagram");
    check.extend(p.rest.iter().cloned());
    check.extend([
        "--tile".into(),
        format!("0/{n}"),
        "--out".into(),
        "check".into(),
    ]);
    let super::Command::PhaseDiagram(a) = parse_task("phase-diagram", &check)? else {
        unreachable!("phase-diagram argv")
    };
    if a.command.is_some() {
        bail!("sweep phase-diagram: `merge` is not a sweep; `sweep collect` merges");
    }
    // The rows first (without the check tile), so too many tiles name --tiles.
    let mut untiled = a.clone();
    untiled.tile = None;
    let rows = untiled.phase_settings()?.columns_rows().1.len();
    super::phase_diagram::check_tiles(n, rows)?;
    a.settings()?;
    super::phase_diagram::load_problem(&a)?;
    let mut tasks = Vec::new();
    for i in 0..n {
        let out = format!("tiles/tile-{i:03}");
        let mut argv = base_argv("phase-diagram");
        argv.extend(rest.iter().cloned());
        argv.extend([
            "--tile".into(),
            format!("{i}/{n}"),
            "--out".into(),
            out.clone(),
        ]);
        tasks.push(Task::new(i, format!("tile {i}/{n}"), out, argv));
    }
    Ok((tasks, input))
}

fn absolute(dir: &Path) -> Result<PathBuf> {
    std::path::absolute(dir).with_context(|| format!("{}: cannot resolve", dir.display()))
}

/// `sweep KIND ...`: define (or re-check) the sweep in DIR, then run or submit what is
/// not done.
fn define_and_run(kind: Kind, raw: &[String]) -> Result<()> {
    if raw.iter().any(|a| a == "--help" || a == "-h") {
        let help = match kind {
            Kind::Train => TRAIN_HELP,
            Kind::Stress => STRESS_HELP,
            Kind::PhaseDiagram => PHASE_HELP,
        };
        use std::io::Write as _;
        // A closed pipe (`| head`) is an error main() reports quietly, not a panic.
        writeln!(std::io::stdout(), "{help}{EXEC_HELP}")?;
        return Ok(());
    }
    let own: &[&str] = match kind {
        Kind::Train => &["--preset", "--env", "--seeds"],
        Kind::Stress => &["--shards"],
        Kind::PhaseDiagram => &["--tiles"],
    };
    let p = parse(kind.name(), raw, own)?;
    let Some(dir) = p.out.clone() else {
        bail!("sweep {}: --out DIR is required", kind.name())
    };
    // Everything is checked before anything is written or submitted.
    if p.executor == Executor::Slurm && !p.dry_run && slurm::which("sbatch").is_none() {
        bail!("--executor slurm: sbatch is not on PATH (is this a Slurm login node?); use --executor local or --dry-run");
    }
    let (tasks, input) = match kind {
        Kind::Train => (train_tasks(&p)?, None),
        Kind::Stress => (stress_tasks(&p)?, None),
        Kind::PhaseDiagram => phase_tasks(&p)?,
    };
    let mut file = SweepFile {
        format: sweep::FORMAT.into(),
        kind,
        spec: p.spec.clone(),
        tasks,
        submissions: Vec::new(),
    };
    crate::io::check_out_dir(&dir)?;
    let existing = dir.join(sweep::SWEEP_FILE);
    if existing.exists() {
        let old = SweepFile::load(&dir)?;
        if let Some(diff) = old.difference(&file) {
            bail!(
                "--out {}: holds a different sweep ({diff}); use another --out",
                dir.display()
            );
        }
        if let Some((src, local)) = &input {
            let (a, b) = (std::fs::read(src), std::fs::read(dir.join(local)));
            if a.ok() != b.ok() {
                bail!(
                    "--out {}: holds a different sweep (its {local} differs from {}); use another --out",
                    dir.display(),
                    src.display()
                );
            }
        }
        file.submissions = old.submissions;
    } else if dir.is_dir()
        && std::fs::read_dir(&dir)
            .map(|mut d| d.next().is_some())
            .unwrap_or(false)
    {
        bail!(
            "--out {}: exists and holds no {}; expected a new directory or a sweep directory",
            dir.display(),
            sweep::SWEEP_FILE
        );
    }
    let abs = absolute(&dir)?;
    slurm::check_no_control("--out", &abs.to_string_lossy())?;
    let exe = std::env::current_exe().context("cannot locate the crossnorm binary")?;
    if p.executor == Executor::Slurm {
        slurm::check_no_control("the crossnorm binary's path", &exe.to_string_lossy())?;
    }
    let dir = absolute(&crate::io::create_out_dir(&dir)?)?;
    // What a killed earlier `sweep` left: its temporaries (sweep.json, inputs/), and
    // those of tasks that were killed mid-write when none is queued or running now.
    crate::io::remove_stale_temps(&dir);
    crate::io::remove_stale_temps(&dir.join("inputs"));
    let states = sweep::states(&dir, &file)?;
    if !states.iter().any(TaskState::is_active) {
        crate::io::remove_stale_temps(&sweep::status_dir(&dir));
    }
    for sub in ["logs", "status"] {
        std::fs::create_dir_all(dir.join(sub))
            .with_context(|| format!("{}: cannot create directory", dir.join(sub).display()))?;
    }
    if let Some((src, local)) = &input {
        let bytes = std::fs::read(src)
            .with_context(|| format!("--problem {}: cannot read", src.display()))?;
        std::fs::create_dir_all(dir.join("inputs")).with_context(|| {
            format!("{}: cannot create directory", dir.join("inputs").display())
        })?;
        crate::io::write_atomic(&dir.join(local), &bytes)?;
    }
    file.save(&dir)?;

    let todo: Vec<usize> = states
        .iter()
        .enumerate()
        .filter(|(_, s)| !matches!(s, TaskState::Done) && !s.is_active())
        .map(|(i, _)| i)
        .collect();
    let done = states.iter().filter(|s| **s == TaskState::Done).count();
    let active = states.iter().filter(|s| s.is_active()).count();
    eprintln!(
        "sweep {}: {} tasks in {}: {done} done, {active} queued or running, {} to run",
        kind.name(),
        file.tasks.len(),
        dir.display(),
        todo.len()
    );
    if todo.is_empty() {
        return Ok(());
    }
    match p.executor {
        Executor::Local => {
            if p.dry_run {
                for &i in &todo {
                    println!(
                        "(cd {} && {})",
                        sweep::shell_quote(&dir.to_string_lossy()),
                        file.tasks[i].command
                    );
                }
                return Ok(());
            }
            let jobs = p
                .jobs
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            for &i in &todo {
                sweep::clear_failed(&dir, i);
            }
            file.submissions.push(Submission {
                executor: "local".into(),
                indices: todo.clone(),
                job_id: None,
                pid: Some(std::process::id()),
                host: Some(sweep::hostname()),
                time: sweep::now_secs(),
            });
            file.save(&dir)?;
            let outcome = sweep::local::run(&dir, &exe, &todo, jobs)?;
            eprintln!(
                "sweep {}: {} done, {} failed, {} interrupted; `crossnorm sweep status {}` for details",
                kind.name(),
                outcome.done.len(),
                outcome.failed.len(),
                outcome.interrupted.len(),
                dir.display()
            );
            if !outcome.interrupted.is_empty() {
                return Err(Unfinished {
                    message: format!(
                        "sweep {}: interrupted; tasks {} saved their state or did not start; run the same command again to continue",
                        kind.name(),
                        sweep::array_spec(&outcome.interrupted)
                    ),
                    code: signal::EXIT_INTERRUPTED,
                }
                .into());
            }
            if !outcome.failed.is_empty() {
                return Err(Unfinished {
                    message: format!(
                        "sweep {}: tasks {} failed (their logs: {}/logs/I.log); fix the cause and run the same command again to rerun only them",
                        kind.name(),
                        sweep::array_spec(&outcome.failed),
                        dir.display()
                    ),
                    code: 1,
                }
                .into());
            }
            Ok(())
        }
        Executor::Slurm => {
            let mut opts = p.slurm.clone();
            opts.max_running = p.jobs;
            let script_path = dir.join("sweep.sbatch");
            crate::io::write_atomic(
                &script_path,
                slurm::script(kind, &dir, &exe, &todo, &opts)?.as_bytes(),
            )?;
            if p.dry_run {
                println!(
                    "sbatch {}",
                    sweep::shell_quote(&script_path.to_string_lossy())
                );
                return Ok(());
            }
            for &i in &todo {
                sweep::clear_failed(&dir, i);
            }
            let job_id = slurm::submit(&script_path)?;
            file.submissions.push(Submission {
                executor: "slurm".into(),
                indices: todo.clone(),
                job_id: Some(job_id.clone()),
                pid: None,
                host: None,
                time: sweep::now_secs(),
            });
            file.save(&dir)?;
            println!("{job_id}");
            eprintln!(
                "submitted array job {job_id} (elements {}); `crossnorm sweep wait {}` blocks until they end",
                sweep::array_spec(&todo),
                dir.display()
            );
            Ok(())
        }
    }
}

/// `sweep task DIR --index I`: run one task from DIR, skipping it if done, resuming a
/// training run from its checkpoint, starting a half-finished shard or tile over.
fn run_task(dir: &Path, index: usize) -> Result<()> {
    let dir = absolute(dir)?;
    let file = SweepFile::load(&dir)?;
    let task = file.task(index)?.clone();
    if sweep::is_done(&dir, index) {
        eprintln!("task {index} ({}): already done", task.name);
        return Ok(());
    }
    std::fs::create_dir_all(sweep::status_dir(&dir)).with_context(|| {
        format!(
            "{}: cannot create directory",
            sweep::status_dir(&dir).display()
        )
    })?;
    sweep::mark_running(&dir, index)?;
    // Task paths are relative to the sweep directory.
    std::env::set_current_dir(&dir).with_context(|| format!("{}: cannot enter", dir.display()))?;
    let out = Path::new(&task.out);
    let argv: Vec<String> =
        if file.kind == Kind::Train && out.join(crate::rl::checkpoint::FILE).exists() {
            let mut a = base_argv("train");
            a.extend(["--resume".into(), task.out.clone(), "--quiet".into()]);
            a
        } else {
            // No state worth keeping: a stress shard or tile, or a run without a checkpoint.
            if out.exists() {
                std::fs::remove_dir_all(out).with_context(|| {
                    format!(
                        "{}: cannot remove the unfinished output",
                        dir.join(out).display()
                    )
                })?;
            }
            task.argv.clone()
        };
    eprintln!(
        "== task {index} ({}): crossnorm {}",
        task.name,
        argv.iter()
            .map(|a| sweep::shell_quote(a))
            .collect::<Vec<_>>()
            .join(" ")
    );
    let result = parse_task(file.kind.name(), &argv).and_then(|command| {
        super::run(super::Cli {
            threads: Some(1),
            command,
        })
    });
    match result {
        Ok(()) => {
            sweep::mark_done(&dir, index)?;
            eprintln!("== task {index} ({}): done", task.name);
            Ok(())
        }
        Err(e) if e.downcast_ref::<signal::Interrupted>().is_some() => {
            sweep::mark_interrupted(&dir, index);
            Err(e)
        }
        Err(e) => {
            let msg: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            sweep::mark_failed(&dir, index, &msg.join(": "))?;
            Err(e)
        }
    }
}

fn status(dir: &Path) -> Result<Vec<TaskState>> {
    let file = SweepFile::load(dir)?;
    let states = sweep::states(dir, &file)?;
    print!("{}", sweep::status_table(dir, &file, &states));
    Ok(states)
}

fn wait(dir: &Path, poll: f64) -> Result<()> {
    let max = crate::limits::MAX_POLL_SECONDS;
    if !(poll.is_finite() && poll > 0.0 && poll <= max) {
        bail!("--poll {poll}: expected a positive number of seconds, at most {max} (docs/cli.md, Limits)");
    }
    let file = SweepFile::load(dir)?;
    loop {
        let states = sweep::states(dir, &file)?;
        if !states.iter().any(TaskState::is_active) {
            print!("{}", sweep::status_table(dir, &file, &states));
            let bad = states.iter().filter(|s| **s != TaskState::Done).count();
            if bad > 0 {
                return Err(Unfinished {
                    message: format!(
                        "sweep {}: {bad} of {} tasks did not succeed",
                        dir.display(),
                        states.len()
                    ),
                    code: 1,
                }
                .into());
            }
            return Ok(());
        }
        std::thread::sleep(std::time::Duration::from_secs_f64(poll));
    }
}

fn collect(dir: &Path) -> Result<()> {
    let file = SweepFile::load(dir)?;
    let states = sweep::states(dir, &file)?;
    let unfinished: Vec<usize> = (0..states.len())
        .filter(|&i| states[i] != TaskState::Done)
        .collect();
    if !unfinished.is_empty() {
        bail!(
            "sweep collect {}: tasks {} are not done (see `crossnorm sweep status`)",
            dir.display(),
            sweep::array_spec(&unfinished)
        );
    }
    let outs: Vec<PathBuf> = file.tasks.iter().map(|t| dir.join(&t.out)).collect();
    let merged = dir.join("merged");
    match file.kind {
        Kind::Stress => {
            let result = crate::stress::run::merge(&outs, &merged)?;
            super::stress::draw(&merged, &result)?;
            print!("{}", crate::stress::summary::table(&result.summary));
        }
        Kind::PhaseDiagram => super::phase_diagram::merge(&outs, &merged)?,
        Kind::Train => {
            let runs = outs
                .iter()
                .map(|d| crate::plot::curves::read_run(d))
                .collect::<Result<Vec<_>>>()?;
            crate::io::create_out_dir(&merged)?;
            crate::io::remove_stale_temps(&merged);
            for p in crate::plot::curves::write_curves(&merged, &runs, 5)? {
                println!("{}", p.display());
            }
            // The statistics of `crossnorm report` with its defaults (10 000 resamples,
            // seed 0); pairs and a reference preset need `crossnorm report` itself.
            let report = crate::report::build(
                &runs,
                crate::report::Options {
                    reps: 10_000,
                    seed: 0,
                    level: 0.95,
                    reference: None,
                    pairs: Vec::new(),
                    at_step: None,
                },
            )?;
            for p in crate::report::write(&merged, &report)? {
                println!("{}", p.display());
            }
        }
    }
    eprintln!("collected {} tasks into {}", outs.len(), merged.display());
    Ok(())
}

pub fn run(args: Args) -> Result<()> {
    match args.command {
        SweepCommand::Train(r) => define_and_run(Kind::Train, &r.args),
        SweepCommand::Stress(r) => define_and_run(Kind::Stress, &r.args),
        SweepCommand::PhaseDiagram(r) => define_and_run(Kind::PhaseDiagram, &r.args),
        SweepCommand::Status(d) => status(&d.dir).map(|_| ()),
        SweepCommand::Wait(w) => wait(&w.dir, w.poll),
        SweepCommand::Collect(d) => collect(&d.dir),
        SweepCommand::Task(t) => run_task(&t.dir, t.index),
    }
}
