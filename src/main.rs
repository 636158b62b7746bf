//! The `taskplace` command line: a thin shell over the library.

use std::io::{BufRead, Write};
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};

use taskplace::domain::report::{check_placement, evaluate_report, scan};
use taskplace::domain::robot::Robot;
use taskplace::domain::robot::import::{ImportOptions, MeshFiles, import};
use taskplace::domain::solve::{DomainError, solve};
use taskplace::domain::spec::JobSpec;
use taskplace::domain::study::{CandidateOutcome, MAX_CANDIDATES, StudySpec, rank, within_candidate};
use taskplace::domain::task::Placement;
use taskplace::experiments;
use taskplace::jobs::Limits;
use taskplace::progress::BarObserver;

#[derive(Parser)]
#[command(
    name = "taskplace",
    version,
    about = "Optimal task placement for manipulability and mechanical power"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// The `serve` variant holds every server flag; the enum is parsed once at start-up, so its size is moot.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Command {
    /// List the built-in robots, or print one's full model with `show NAME`.
    Robots {
        #[command(subcommand)]
        action: Option<RobotsAction>,
    },
    /// Evaluate one placement of a job (default: its initial placement), or scan many with --placements.
    Evaluate {
        /// The job document (JSON).
        job: PathBuf,
        /// The placement β,δx,δy,δz (rad, m).
        #[arg(long, allow_hyphen_values = true, conflicts_with = "placements")]
        placement: Option<String>,
        /// A file with one JSON array [β,δx,δy,δz] per line; prints one compact JSON line each, in order.
        #[arg(long)]
        placements: Option<PathBuf>,
        /// Also write the task path as placed, its failing samples marked, as an SVG plot to this file.
        #[arg(long, conflicts_with = "placements")]
        svg: Option<PathBuf>,
    },
    /// Optimise a job's placement for every k (docs/method.md §6–§7); the result JSON goes to stdout, progress to
    /// stderr.
    Solve {
        /// The job document (JSON).
        job: PathBuf,
        /// Also write the tunneling history and the task paths as SVG plots into this directory.
        #[arg(long)]
        svg: Option<PathBuf>,
    },
    /// Place each of several robots for one job's task and rank them (a comparison study, docs/jobs.md
    /// "Which robot"); the ranking JSON goes to stdout, progress to stderr.
    Compare {
        /// The job document (JSON); each candidate's robot replaces its `robot`.
        job: PathBuf,
        /// The candidates: built-in robot names, comma-separated.
        #[arg(long, value_delimiter = ',', required = true)]
        robots: Vec<String>,
        /// How every candidate stands: floor (default), ceiling or wall.
        #[arg(long)]
        mount: Option<String>,
        /// energy, peak_power, min_manipulability or torque_utilisation.
        #[arg(long, default_value = "energy")]
        rank_by: String,
    },
    /// Run the paper's three experiments and print them beside the paper's Tables 1–3.
    Experiments,
    /// Serve REST and gRPC on one port, with the job queue and the store.
    Serve(Box<ServeArgs>),
    /// Exit 0 if a server answers `GET /readyz` with 200 (for a container health check).
    Healthcheck {
        /// Address of the server.
        #[arg(long, env = "TASKPLACE_ADDR", default_value = "127.0.0.1:8080")]
        addr: String,
    },
}

#[derive(clap::Args)]
struct ServeArgs {
    /// Address to listen on (REST and gRPC).
    #[arg(long, env = "TASKPLACE_ADDR", default_value = "127.0.0.1:8080")]
    addr: std::net::SocketAddr,
    /// The store: `sqlite://PATH` (created with its folder and schema if missing), or
    /// `postgres://USER@HOST:PORT/DB`, which any number of replicas share.
    #[arg(long, env = "TASKPLACE_DATABASE_URL", default_value = taskplace::server::DEFAULT_DATABASE_URL)]
    database_url: String,
    /// Threads computing jobs at once, shared fairly between the running jobs (default: the number of cores).
    #[arg(long, env = "TASKPLACE_WORKERS")]
    workers: Option<usize>,
    /// Jobs computing at once.
    #[arg(long, env = "TASKPLACE_MAX_RUNNING")]
    max_running: Option<usize>,
    /// Evaluations (`/v1/evaluate`, `Evaluate`) computing at once, on threads of their own that jobs
    /// cannot take; more get 429 / RESOURCE_EXHAUSTED with a retry-after.
    #[arg(long, env = "TASKPLACE_MAX_EVALUATES")]
    max_evaluates: Option<usize>,
    /// Most queued jobs; more get 429 / RESOURCE_EXHAUSTED.
    #[arg(long, env = "TASKPLACE_QUEUE_CAPACITY")]
    queue_capacity: Option<u64>,
    /// API keys, one `NAME KEY` per line; re-read when it changes and on SIGHUP. Without it the server
    /// needs no key and every caller sees every job.
    #[arg(long, env = "TASKPLACE_API_KEYS_FILE")]
    api_keys_file: Option<PathBuf>,
    /// How long an event-stream ticket (`POST /v1/jobs/{id}/events/ticket`) opens streams; whole
    /// seconds, at least 1s. An open stream stays open; a browser that reconnects later asks for a new one.
    #[arg(long, env = "TASKPLACE_TICKET_TTL", default_value = "5m")]
    ticket_ttl: humantime::Duration,
    /// Origins browsers may call from, comma-separated (`https://planner.example.com`), or `*`.
    #[arg(long, env = "TASKPLACE_CORS_ORIGINS", value_delimiter = ',')]
    cors_origins: Vec<String>,
    /// Largest request body (REST) or message (gRPC), bytes.
    #[arg(long, env = "TASKPLACE_MAX_BODY_BYTES", default_value_t = taskplace::api::rest::MAX_BODY_BYTES)]
    max_body_bytes: usize,
    /// Most reference points of a task (or samples of a `path`).
    #[arg(long, env = "TASKPLACE_MAX_POINTS", default_value_t = Limits::default().max_points)]
    max_points: usize,
    /// Most samples N of a task.
    #[arg(long, env = "TASKPLACE_MAX_SAMPLES", default_value_t = Limits::default().max_samples)]
    max_samples: usize,
    /// Most joints of a robot.
    #[arg(long, env = "TASKPLACE_MAX_JOINTS", default_value_t = Limits::default().max_joints)]
    max_joints: usize,
    /// Most k values of a job.
    #[arg(long, env = "TASKPLACE_MAX_K_VALUES", default_value_t = Limits::default().max_k_values)]
    max_k_values: usize,
    /// Most obstacles of a job's cell.
    #[arg(long, env = "TASKPLACE_MAX_OBSTACLES", default_value_t = Limits::default().max_obstacles)]
    max_obstacles: usize,
    /// Most candidates of a comparison study.
    #[arg(long, env = "TASKPLACE_MAX_CANDIDATES", default_value_t = Limits::default().max_candidates)]
    max_candidates: usize,
    /// Largest `optimizer.max_cycles` (per k) a job may ask for.
    #[arg(long, env = "TASKPLACE_MAX_CYCLES", default_value_t = Limits::default().max_cycles)]
    max_cycles: u32,
    /// Largest `optimizer.max_evaluations` (per k) a job may ask for.
    #[arg(long, env = "TASKPLACE_MAX_EVALUATIONS", default_value_t = Limits::default().max_evaluations)]
    max_evaluations: u64,
    /// Wall-clock limit of a job from its first start, across attempts (`90s`, `30m`, `2h`; `off` for
    /// none); the job then fails with `timeout` and keeps its best-so-far.
    #[arg(long, env = "TASKPLACE_JOB_TIMEOUT", default_value = "1h")]
    job_timeout: String,
    /// How long the events and k values of an ended job are kept (`30d`, `12h`; `off` to keep them for
    /// ever); the job's record and result are kept regardless, and its event stream then replays only its
    /// status.
    #[arg(long, env = "TASKPLACE_RETENTION", default_value = "30d")]
    retention: String,
    /// Most queued jobs of one API key (default: the queue capacity).
    #[arg(long, env = "TASKPLACE_MAX_QUEUED_PER_KEY")]
    max_queued_per_key: Option<u64>,
    /// How long a store operation waits for a locked database before answering 503.
    #[arg(long, env = "TASKPLACE_STORE_BUSY_TIMEOUT", default_value = "5s")]
    store_busy_timeout: humantime::Duration,
    /// How long a running job stays leased to this replica without a renewal (renewed every third of
    /// it); a replica that dies has its jobs run again elsewhere after about this long.
    #[arg(long, env = "TASKPLACE_LEASE_TTL", default_value = "30s")]
    lease_ttl: humantime::Duration,
    /// Runs a job may start: when the lease of its last one lapses, it fails with `abandoned`.
    #[arg(long, env = "TASKPLACE_MAX_ATTEMPTS", default_value_t = 3)]
    max_attempts: u32,
    /// This replica's name in leases and logs (a random suffix is added; default `replica`).
    #[arg(long, env = "TASKPLACE_REPLICA_ID")]
    replica_id: Option<String>,
    /// For tests only: the k value of index K, once computed, holds back its end until FILE exists or its
    /// job stops, so that a test acts on a job in the middle of it whatever the machine's speed.
    #[arg(long, hide = true, value_name = "K:FILE")]
    hold_k_end: Option<String>,
}

fn serve(args: ServeArgs) -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("TASKPLACE_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        // The log goes to stderr (stdout is for data); colours only on a terminal.
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let mut jobs = taskplace::jobs::JobsConfig::default();
    if let Some(n) = args.workers {
        anyhow::ensure!(n > 0, "--workers must be at least 1");
        jobs.workers = n;
    }
    if let Some(n) = args.max_running {
        anyhow::ensure!(n > 0, "--max-running must be at least 1");
        jobs.max_running = n;
    }
    if let Some(n) = args.max_evaluates {
        anyhow::ensure!(n > 0, "--max-evaluates must be at least 1");
        jobs.max_evaluates = n;
    }
    if let Some(n) = args.queue_capacity {
        jobs.queue_capacity = n;
    }
    jobs.lease_ttl = args.lease_ttl.into();
    anyhow::ensure!(
        jobs.lease_ttl >= std::time::Duration::from_millis(300),
        "--lease-ttl must be at least 300ms (it is renewed every third of it)"
    );
    anyhow::ensure!(
        std::time::Duration::from(args.ticket_ttl) >= std::time::Duration::from_secs(1),
        "--ticket-ttl must be at least 1s (tickets say their expiry in whole seconds)"
    );
    anyhow::ensure!(args.max_attempts > 0, "--max-attempts must be at least 1");
    jobs.max_attempts = args.max_attempts;
    jobs.replica_id = taskplace::jobs::replica_id(args.replica_id.as_deref());
    if let Some(hold) = &args.hold_k_end {
        let (k, file) = hold
            .split_once(':')
            .with_context(|| format!("--hold-k-end `{hold}`: K:FILE"))?;
        let k = k
            .parse()
            .with_context(|| format!("--hold-k-end `{hold}`: K is a k index"))?;
        jobs.hold_k_end = Some(taskplace::jobs::KHold::until_file(k, file.into()));
    }
    jobs.retention = match args.retention.as_str() {
        "off" | "none" => None,
        t => {
            let age =
                humantime::parse_duration(t).with_context(|| format!("--retention `{t}` (e.g. 30d, 12h, off)"))?;
            anyhow::ensure!(!age.is_zero(), "--retention must be longer than 0 (or `off`)");
            Some(age)
        }
    };
    jobs.limits = Limits {
        max_points: args.max_points,
        max_samples: args.max_samples,
        max_joints: args.max_joints,
        max_k_values: args.max_k_values,
        max_obstacles: args.max_obstacles,
        max_candidates: args.max_candidates,
        max_cycles: args.max_cycles,
        max_evaluations: args.max_evaluations,
        job_timeout: match args.job_timeout.as_str() {
            "off" | "none" | "0" => None,
            t => Some(
                humantime::parse_duration(t)
                    .with_context(|| format!("--job-timeout `{t}` (e.g. 90s, 30m, 2h, off)"))?,
            ),
        },
        max_queued_per_key: args.max_queued_per_key,
    };
    let config = taskplace::server::ServerConfig {
        addr: args.addr,
        database_url: args.database_url,
        store: taskplace::store::StoreOptions {
            busy_timeout: args.store_busy_timeout.into(),
        },
        jobs,
        api_keys_file: args.api_keys_file,
        ticket_ttl: args.ticket_ttl.into(),
        cors_origins: args.cors_origins.into_iter().filter(|o| !o.trim().is_empty()).collect(),
        max_body_bytes: args.max_body_bytes,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("taskplace-io")
        .build()?;
    rt.block_on(async {
        let server = taskplace::server::Server::bind(config).await?;
        eprintln!("taskplace listening on http://{}", server.local_addr());
        server.run_until(taskplace::server::shutdown_signal()).await?;
        anyhow::Ok(())
    })
}

#[derive(Subcommand)]
enum RobotsAction {
    /// Print a built-in robot's full JSON model.
    Show { name: String },
    /// Import a URDF file (expanded: run xacro first): the robot JSON on stdout, what was done on stderr.
    Import {
        /// The URDF file.
        file: PathBuf,
        /// The tip link (default: the one leaf reached through the most movable joints).
        #[arg(long)]
        tip: Option<String>,
        /// The base link (default: the root link).
        #[arg(long)]
        base: Option<String>,
        /// The robot's name (default: the URDF's).
        #[arg(long)]
        name: Option<String>,
        /// Where `<mesh>` files are found: `package://PKG/PATH` as DIR/PKG/PATH or DIR/PATH, a relative
        /// name beside the URDF or in DIR. May be given more than once. Meshes not found become capsules
        /// fitted to their links (the report says which).
        #[arg(long)]
        mesh_dir: Vec<PathBuf>,
    },
}

/// The files a `<mesh filename>` may name, in the order they are tried: `package://PKG/PATH` in each
/// mesh folder as PKG/PATH, then as PATH (a checkout of the package itself); `file://PATH` and absolute
/// paths as they are; a relative name beside the URDF, then in each mesh folder.
fn mesh_candidates(filename: &str, urdf_dir: &std::path::Path, mesh_dirs: &[PathBuf]) -> Vec<PathBuf> {
    if let Some(rest) = filename.strip_prefix("package://") {
        let (package, path) = rest.split_once('/').unwrap_or((rest, ""));
        let mut out: Vec<PathBuf> = mesh_dirs.iter().map(|d| d.join(package).join(path)).collect();
        out.extend(mesh_dirs.iter().map(|d| d.join(path)));
        return out;
    }
    let path = std::path::Path::new(filename.strip_prefix("file://").unwrap_or(filename));
    if path.is_absolute() {
        return vec![path.to_path_buf()];
    }
    std::iter::once(urdf_dir.join(path))
        .chain(mesh_dirs.iter().map(|d| d.join(path)))
        .collect()
}

/// Read a mesh the URDF names: the first candidate file that exists, at most `MAX_MESH_BYTES`.
fn read_mesh(filename: &str, urdf_dir: &std::path::Path, mesh_dirs: &[PathBuf]) -> Result<Vec<u8>, String> {
    use taskplace::domain::robot::import::MAX_MESH_BYTES;
    let candidates = mesh_candidates(filename, urdf_dir, mesh_dirs);
    for c in &candidates {
        if let Ok(meta) = std::fs::metadata(c) {
            if meta.len() > MAX_MESH_BYTES as u64 {
                return Err(format!(
                    "{} has {} bytes, more than the {MAX_MESH_BYTES} read",
                    c.display(),
                    meta.len()
                ));
            }
            return std::fs::read(c).map_err(|e| format!("reading {}: {e}", c.display()));
        }
    }
    if candidates.is_empty() {
        return Err("a package:// file needs --mesh-dir".into());
    }
    let tried: Vec<String> = candidates.iter().map(|c| c.display().to_string()).collect();
    Err(format!("not found (tried {})", tried.join(", ")))
}

fn read_job(path: &PathBuf) -> Result<JobSpec> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    JobSpec::from_json(&text).with_context(|| format!("{} is not a valid job", path.display()))
}

fn parse_placement(s: &str) -> Result<Placement> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .context("--placement takes four numbers β,δx,δy,δz")?;
    let Ok(a) = <[f64; 4]>::try_from(v.as_slice()) else {
        bail!("--placement takes four numbers β,δx,δy,δz, got {}", v.len());
    };
    Ok(Placement::from(a))
}

fn main() -> Result<()> {
    match run(Cli::parse()) {
        // A reader that stops early (`taskplace robots show ur5e | head`) closes stdout: what it wanted
        // it has, so the command ends quietly rather than with an error.
        Err(e) if closed_stdout(&e) => Ok(()),
        other => other,
    }
}

/// Whether `e` is a write to a stdout whose reader has gone.
fn closed_stdout(e: &anyhow::Error) -> bool {
    e.chain().any(|cause| {
        cause
            .downcast_ref::<std::io::Error>()
            .map(std::io::Error::kind)
            .or_else(|| {
                cause
                    .downcast_ref::<serde_json::Error>()
                    .and_then(serde_json::Error::io_error_kind)
            })
            == Some(std::io::ErrorKind::BrokenPipe)
    })
}

fn run(cli: Cli) -> Result<()> {
    let cli = match cli.command {
        Command::Serve(args) => return serve(*args),
        Command::Healthcheck { addr } => {
            let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
            return rt
                .block_on(taskplace::server::healthcheck(&addr))
                .map_err(|e| anyhow::anyhow!(e));
        }
        other => Cli { command: other },
    };
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    match cli.command {
        Command::Robots { action: None } => {
            for r in Robot::builtins() {
                writeln!(
                    out,
                    "{}\t{} joints\treach {:.3} m\t{}",
                    r.name,
                    r.dof(),
                    r.reach(),
                    r.source.as_deref().or(r.description.as_deref()).unwrap_or("")
                )?;
            }
        }
        Command::Robots {
            action: Some(RobotsAction::Show { name }),
        } => {
            let r = Robot::builtin(&name)?;
            serde_json::to_writer_pretty(&mut out, &r)?;
            writeln!(out)?;
        }
        Command::Robots {
            action:
                Some(RobotsAction::Import {
                    file,
                    tip,
                    base,
                    name,
                    mesh_dir,
                }),
        } => {
            let bytes = std::fs::read(&file).with_context(|| format!("reading {}", file.display()))?;
            let text = String::from_utf8(bytes).with_context(|| format!("{} is not UTF-8", file.display()))?;
            let urdf_dir = file.parent().map(PathBuf::from).unwrap_or_default();
            let opts = ImportOptions {
                tip,
                base,
                name,
                max_bytes: taskplace::api::rest::MAX_BODY_BYTES,
                meshes: Some(MeshFiles::new(move |f| read_mesh(f, &urdf_dir, &mesh_dir))),
            };
            let imported =
                import(&text, &opts).map_err(|e| anyhow::anyhow!("{}: {}: {e}", file.display(), e.element()))?;
            serde_json::to_writer_pretty(&mut out, &imported.robot)?;
            writeln!(out)?;
            eprintln!("{}", serde_json::to_string_pretty(&imported.report)?);
        }
        Command::Evaluate {
            job,
            placement,
            placements: None,
            svg,
        } => {
            let spec = read_job(&job)?;
            let x = placement.as_deref().map(parse_placement).transpose()?;
            let report = evaluate_report(&spec, x)?;
            if let Some(file) = svg {
                taskplace::plots::evaluated_path(&file, &spec, &report)?;
                eprintln!("wrote {}", file.display());
            }
            serde_json::to_writer_pretty(&mut out, &report)?;
            writeln!(out)?;
        }
        Command::Evaluate {
            job,
            placements: Some(file),
            ..
        } => {
            let spec = read_job(&job)?;
            let problem = spec.problem()?;
            let f = std::fs::File::open(&file).with_context(|| format!("reading {}", file.display()))?;
            let mut xs = Vec::new();
            for (i, line) in std::io::BufReader::new(f).lines().enumerate() {
                let line = line?;
                if line.trim().is_empty() {
                    continue;
                }
                let a: [f64; 4] = serde_json::from_str(&line)
                    .with_context(|| format!("{}:{}: expected [β, δx, δy, δz]", file.display(), i + 1))?;
                let x = Placement::from(a);
                check_placement(&format!("line {}", i + 1), &x)?;
                xs.push(x);
            }
            for line in scan(&problem, &xs) {
                serde_json::to_writer(&mut out, &line)?;
                writeln!(out)?;
            }
        }
        Command::Solve { job, svg } => {
            let spec = read_job(&job)?;
            let k = spec.k_values()?.len();
            let observer = BarObserver::new(k as u64, "solving");
            let result = solve(&spec, &observer);
            observer.finish();
            let result = result?;
            if let Some(dir) = svg {
                for path in taskplace::plots::write_all(&dir, &spec, &result)? {
                    eprintln!("wrote {}", path.display());
                }
            }
            serde_json::to_writer_pretty(&mut out, &result)?;
            writeln!(out)?;
        }
        Command::Compare {
            job,
            robots,
            mount,
            rank_by,
        } => {
            let text = std::fs::read_to_string(&job).with_context(|| format!("reading {}", job.display()))?;
            let doc: serde_json::Value =
                serde_json::from_str(&text).with_context(|| format!("{} is not JSON", job.display()))?;
            let candidates: Vec<serde_json::Value> = robots
                .iter()
                .map(|r| match &mount {
                    Some(m) => serde_json::json!({"robot": r, "mount": m}),
                    None => serde_json::json!({"robot": r}),
                })
                .collect();
            let study: StudySpec = taskplace::domain::error::from_json_value(
                serde_json::json!({"job": doc, "candidates": candidates, "rank_by": rank_by}),
            )?;
            let jobs = study.candidate_jobs(MAX_CANDIDATES)?;
            let mut outcomes = Vec::with_capacity(jobs.len());
            for (i, spec) in jobs.iter().enumerate() {
                let k = spec.k_values().map_err(|e| within_candidate(e, i))?.len();
                let observer = BarObserver::new(k as u64, &study.candidates[i].robot_name());
                let result = solve(spec, &observer);
                observer.finish();
                outcomes.push((
                    None,
                    match result {
                        Ok(r) => CandidateOutcome::Placed(Box::new(r.best)),
                        Err(DomainError::Spec(e)) => return Err(within_candidate(e, i).into()),
                        Err(e) => CandidateOutcome::NotPlaced(e.to_string()),
                    },
                ));
            }
            serde_json::to_writer_pretty(&mut out, &rank(&study, outcomes))?;
            writeln!(out)?;
        }
        Command::Experiments => {
            for (i, text) in experiments::EXPERIMENTS.iter().enumerate() {
                let spec = JobSpec::from_json(text)?;
                let k = spec.k_values()?.len();
                let observer = BarObserver::new(k as u64, &format!("experiment {}", i + 1));
                let started = std::time::Instant::now();
                let result = solve(&spec, &observer);
                observer.finish();
                let result = result?;
                write!(out, "{}", experiments::table(i, &result, started.elapsed()))?;
            }
        }
        Command::Serve(_) | Command::Healthcheck { .. } => unreachable!("handled above"),
    }
    Ok(())
}
