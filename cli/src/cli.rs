//! The `dyad` command.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use clap::{Parser, Subcommand};
use dyad_kit::server::Limits;
use dyad_proto::common::v1::Group;

use crate::demo;
// `dyad session` (cli/src/session.rs), declared here beside its subcommand.
#[path = "session.rs"]
pub mod session;
use crate::platform::{self, Service};
use dyad_gateway::clinic;

#[derive(Debug, Parser)]
#[command(
    name = "dyad",
    version,
    about = "Dyad: robot-assisted rehabilitation research platform"
)]
pub struct Cli {
    /// Log to the terminal (stderr). Servers always do; `demo` logs to DIR/dyad.log and the
    /// other commands log nothing unless this, DYAD_LOG or RUST_LOG is set.
    #[arg(long, short = 'v', global = true)]
    pub verbose: bool,
    #[command(subcommand)]
    pub command: Command,
}

/// A participant group by its one display name ("able-bodied", "stroke").
fn group_arg(v: &str) -> Result<Group, String> {
    use dyad_proto::names::Named;
    Group::from_name(v).ok_or_else(|| {
        let names: Vec<&str> = Group::NAMES.iter().map(|(_, n)| *n).collect();
        format!("must be one of {}", names.join(", "))
    })
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run one service.
    Serve {
        service: Service,
        /// Address to listen on; defaults to 127.0.0.1 and the service's conventional port
        /// (gateway 50051, device-sim 50052, records 50053, assessment 50054,
        /// comms-trainer 50055, task-library 50056, gait 50057).
        #[arg(long, env = "DYAD_ADDR")]
        addr: Option<SocketAddr>,
        /// Gateway only: also serve the clinic web page and HTTP JSON API here (e.g.
        /// 127.0.0.1:8080); none unless given.
        #[arg(long, env = "DYAD_HTTP_ADDR")]
        http_addr: Option<SocketAddr>,
        /// Data directory (records keeps `records.db` here).
        #[arg(long, env = "DYAD_DATA_DIR", default_value = "dyad-data")]
        data_dir: PathBuf,
        /// Gateway only: the device simulator's address (HOST:PORT; a name is resolved once at
        /// start-up, to every address it has); several replicas as the flag repeated or a
        /// comma-separated list (trials are balanced over those that pass their health
        /// check, and a recording cut by a dying replica is made again on another).
        #[arg(
            long,
            env = "DYAD_DEVICE_ADDR",
            default_value = "127.0.0.1:50052",
            value_delimiter = ','
        )]
        device_addr: Vec<String>,
        /// Gateway and assessment: the records service's address.
        #[arg(long, env = "DYAD_RECORDS_ADDR", default_value = "127.0.0.1:50053")]
        records_addr: String,
        /// Gateway only: the assessment service's address; several replicas as the flag
        /// repeated or a comma-separated list (scoring is balanced over those that pass
        /// their health check, and a score that failed with UNAVAILABLE moves to another).
        #[arg(
            long,
            env = "DYAD_ASSESSMENT_ADDR",
            default_value = "127.0.0.1:50054",
            value_delimiter = ','
        )]
        assessment_addr: Vec<String>,
        /// Gateway only: gait's address, served on the gateway's port as an authenticated
        /// pass-through (researchers and admins); several replicas as the flag repeated or a
        /// comma-separated list (balanced, health checked; what moves to another replica
        /// when one fails: deploy/README.md).
        #[arg(
            long,
            env = "DYAD_GAIT_ADDR",
            default_value = "127.0.0.1:50057",
            value_delimiter = ','
        )]
        gait_addr: Vec<String>,
        /// Gateway only: the task library's address (its planner and store), served on the
        /// gateway's port as gait's is; replicas as for --gait-addr.
        #[arg(
            long,
            env = "DYAD_TASKS_ADDR",
            default_value = "127.0.0.1:50056",
            value_delimiter = ','
        )]
        tasks_addr: Vec<String>,
        /// Records, comms-trainer, task-library and gait: a file whose first line is the
        /// served service's database URL (`postgres://...` or a SQLite path). Without it,
        /// DYAD_RECORDS_DATABASE_URL (DYAD_COMMS_DATABASE_URL, DYAD_TASKS_DATABASE_URL,
        /// DYAD_GAIT_DATABASE_URL);
        /// without that, the SQLite file in DIR. The URL is never a flag: it can hold a
        /// password.
        #[arg(long, value_name = "FILE")]
        database_url_file: Option<PathBuf>,
        #[command(flatten)]
        limits: Limits,
    },
    /// Run the whole platform locally and print each service's address.
    Up {
        #[arg(long, env = "DYAD_DATA_DIR", default_value = "dyad-data")]
        data_dir: PathBuf,
        /// Host to bind every service to.
        #[arg(long, default_value = "127.0.0.1")]
        host: std::net::IpAddr,
        /// First port; services take consecutive ports. 0 lets the OS pick free ports.
        #[arg(long, default_value_t = 0)]
        base_port: u16,
        /// The gateway's clinic web page and HTTP JSON API; default on --host, at base port + 7
        /// with --base-port, else a port the OS picks (printed, and in --addr-file as
        /// `gateway_http`).
        #[arg(long)]
        http_addr: Option<SocketAddr>,
        /// Also write the addresses as JSON to this file (for scripts and tests).
        #[arg(long)]
        addr_file: Option<PathBuf>,
        /// Assessment replicas to run (1 to 16); the gateway balances scoring over them.
        #[arg(long, env = "DYAD_ASSESSMENT_REPLICAS", default_value_t = 1,
            value_parser = clap::value_parser!(u16).range(1..=16))]
        assessment_replicas: u16,
        /// Device simulator replicas to run (1 to 16); the gateway balances trials over them.
        #[arg(long, env = "DYAD_DEVICE_REPLICAS", default_value_t = 1,
            value_parser = clap::value_parser!(u16).range(1..=16))]
        device_replicas: u16,
        /// Gait replicas to run (1 to 16) on one store; the gateway serves gait on its port,
        /// balanced over them.
        #[arg(long, env = "DYAD_GAIT_REPLICAS", default_value_t = 1,
            value_parser = clap::value_parser!(u16).range(1..=16))]
        gait_replicas: u16,
        /// Task library replicas (its planner, on one store) to run (1 to 16); the gateway
        /// serves the task library on its port, balanced over them.
        #[arg(long, env = "DYAD_TASKS_REPLICAS", default_value_t = 1,
            value_parser = clap::value_parser!(u16).range(1..=16))]
        tasks_replicas: u16,
        /// Records' database: a file whose first line is the URL (`postgres://...` or a
        /// SQLite path). Without it, DYAD_RECORDS_DATABASE_URL; without that,
        /// DIR/records.db.
        #[arg(long, value_name = "FILE")]
        database_url_file: Option<PathBuf>,
        #[command(flatten)]
        limits: Limits,
    },
    /// Start the platform, run a demo clinic session for a simulated participant, print the
    /// session table and keep the records in DIR/records.db (the services' logs go to
    /// DIR/dyad.log; --verbose shows them instead).
    Demo {
        #[arg(long, default_value = "demo-data")]
        data_dir: PathBuf,
        /// Pseudonymous code of the simulated participant.
        #[arg(long, default_value = "SIM01")]
        participant: String,
        #[arg(long, default_value = "able-bodied", value_parser = group_arg)]
        group: Group,
        /// UE-FMA total (0-66) of a simulated stroke survivor.
        #[arg(long, default_value_t = 40,
            value_parser = clap::value_parser!(u32).range(0..=i64::from(dyad_proto::study::MAX_UE_FMA)))]
        fma: u32,
        /// Repetitions of each (resonance, arm) condition.
        #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=10))]
        repetitions: u32,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Haptic rendering of the ball on.
        #[arg(long)]
        haptics: bool,
    },
    /// Clinic sessions: run (or resume) one visit of a study protocol through the gateway.
    Session {
        #[command(subcommand)]
        command: session::Command,
    },
    /// Simulate one trial with a simulated participant and write it as CSV (synthetic data).
    Simulate(dyad_device_sim::cli::SimulateArgs),
    /// Score a recording from a CSV file (columns fx, fy; optional lifted, green) and print
    /// every QADR metric as JSON. The same code as the assessment service.
    Score(dyad_assessment::cli::ScoreArgs),
    /// Study statistics over a long-format CSV table, printed as JSON (matches R).
    Stats {
        #[command(subcommand)]
        command: dyad_assessment::stats::cli::StatsCommand,
    },
    /// Ergodic task definitions from demonstrations, and the ergodic planner, as JSON.
    Tasks {
        #[command(subcommand)]
        command: dyad_task_library::cli::Command,
    },
    /// Gait segmentation (NCD) of your own kinematics, and generated walking data.
    Gait {
        #[command(subcommand)]
        command: dyad_gait::cli::Command,
    },
    /// Communication-agent training runs on this machine.
    Comms {
        #[command(subcommand)]
        command: dyad_comms_trainer::cli::Command,
    },
    /// The records of a local data directory: CSV export of trials or scores, and erasure of
    /// one participant (from records and from what the gateway keeps; run it while the
    /// platform is stopped, or use the gateway's EraseParticipant while it runs).
    Records {
        #[command(subcommand)]
        command: dyad_records::cli::Command,
    },
    /// Bearer tokens: `create` prints a new one once; every call to a service needs one.
    Token {
        #[command(subcommand)]
        command: crate::token::TokenCommand,
    },
    /// Exit 0 when the service at ADDR reports SERVING, 1 otherwise.
    Healthcheck {
        #[arg(long)]
        addr: SocketAddr,
        /// Service name to ask about; empty asks about the server as a whole.
        #[arg(long, default_value = "")]
        service: String,
        #[arg(long, default_value_t = 3000)]
        timeout_ms: u64,
        /// A TLS listener: --tls-ca (DYAD_TLS_CA) checks it; for mutual TLS the client pair
        /// (or the --tls-cert pair) is presented. The same settings as the service's own.
        #[command(flatten)]
        tls: dyad_kit::tls::TlsArgs,
    },
}

/// Entry point of the `dyad` binary.
pub fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    init_logs(&cli)?;
    // The per-area commands run the library code directly, outside any async runtime (some
    // start their own); the rest serve or call services.
    match cli.command {
        Command::Simulate(args) => dyad_device_sim::cli::simulate(&args),
        Command::Score(args) => {
            print!("{}", dyad_assessment::cli::run_score(&args)?);
            Ok(())
        }
        Command::Stats { command } => print_json(&dyad_assessment::stats::cli::run(&command)?),
        Command::Tasks { command } => dyad_task_library::cli::run(&command),
        Command::Gait { command } => dyad_gait::cli::run(&command),
        Command::Comms { command } => dyad_comms_trainer::cli::run(&command),
        Command::Token { command } => crate::token::run(&command),
        command => tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()?
            .block_on(run(command)),
    }
}

/// Where each command's logs go (see [`dyad_kit::telemetry`]).
fn init_logs(cli: &Cli) -> anyhow::Result<()> {
    use dyad_kit::telemetry::{Sink, init_to, requested_filter};
    let to_terminal = cli.verbose || requested_filter().is_some();
    match &cli.command {
        Command::Serve { .. } | Command::Up { .. } => init_to(Sink::Stderr)?,
        _ if to_terminal => init_to(Sink::Stderr)?,
        Command::Demo { data_dir, .. } => {
            std::fs::create_dir_all(data_dir).map_err(|e| {
                anyhow::anyhow!("cannot create data dir {}: {e}", data_dir.display())
            })?;
            let log = data_dir.join(demo::LOG_FILE);
            init_to(Sink::File(&log))
                .map_err(|e| anyhow::anyhow!("cannot open log file {}: {e}", log.display()))?;
        }
        _ => init_to(Sink::Off)?,
    }
    Ok(())
}

async fn run(cmd: Command) -> anyhow::Result<()> {
    match cmd {
        Command::Serve {
            service,
            addr,
            http_addr,
            data_dir,
            device_addr,
            records_addr,
            assessment_addr,
            gait_addr,
            tasks_addr,
            database_url_file,
            mut limits,
        } => {
            platform::require_tokens(&mut limits, &data_dir)?;
            // TLS files are read and checked before anything listens; the calls this service
            // makes (the gateway's, assessment's to records) take the client side.
            let tls = limits.tls.load()?;
            dyad_kit::tls::install_client(tls.client.clone());
            let addr =
                addr.unwrap_or_else(|| SocketAddr::from(([127, 0, 0, 1], service.default_port())));
            let listener = dyad_kit::server::bind(addr).await?;
            let http = match http_addr {
                Some(a) if service == Service::Gateway => {
                    let l = dyad_kit::server::bind(a).await?;
                    eprintln!(
                        "clinic page    {}",
                        platform::page_url_tls(l.local_addr()?, tls.server.is_some())
                    );
                    Some(l)
                }
                Some(_) => anyhow::bail!("--http-addr is for the gateway only"),
                None => None,
            };
            let mut down = clinic::Downstream::new(
                SocketAddr::from(([127, 0, 0, 1], 0)),
                resolve("--records-addr", &records_addr)?,
                dyad_kit::client::Replicas::new(&resolve_all(
                    "--assessment-addr",
                    &assessment_addr,
                )?)
                .map_err(|e| anyhow::anyhow!("--assessment-addr: {e}"))?,
            )
            .with_device_replicas(
                dyad_kit::client::Replicas::new(&resolve_all("--device-addr", &device_addr)?)
                    .map_err(|e| anyhow::anyhow!("--device-addr: {e}"))?,
            );
            // Only the gateway calls gait and the task library (its pass-throughs); the
            // names are resolved for it alone, so other services start without them.
            if service == Service::Gateway {
                down = down
                    .with_gait_replicas(
                        dyad_kit::client::Replicas::new(&resolve_all("--gait-addr", &gait_addr)?)
                            .map_err(|e| anyhow::anyhow!("--gait-addr: {e}"))?,
                    )
                    .with_tasks_replicas(
                        dyad_kit::client::Replicas::new(&resolve_all("--tasks-addr", &tasks_addr)?)
                            .map_err(|e| anyhow::anyhow!("--tasks-addr: {e}"))?,
                    );
            }
            let ctx = platform::Context {
                data_dir,
                down,
                records_database_url_file: database_url_file,
                records_database_url: None,
            };
            service
                .serve_with_http(
                    listener,
                    http,
                    &ctx,
                    &limits,
                    dyad_kit::server::shutdown_signal(),
                )
                .await
        }
        Command::Up {
            data_dir,
            host,
            base_port,
            http_addr,
            addr_file,
            assessment_replicas,
            device_replicas,
            gait_replicas,
            tasks_replicas,
            database_url_file,
            limits,
        } => {
            let (token_file, _) = platform::local_token(&data_dir)?;
            let records_database_url = dyad_records::database_url(
                database_url_file.as_deref(),
                &data_dir.join(platform::RECORDS_DB),
            )?;
            let mut p = platform::start(
                platform::Config {
                    data_dir,
                    host,
                    base_port,
                    http_addr,
                    limits,
                    records_database_url: Some(records_database_url),
                    assessment_replicas: usize::from(assessment_replicas),
                    device_replicas: usize::from(device_replicas),
                    gait_replicas: usize::from(gait_replicas),
                    tasks_replicas: usize::from(tasks_replicas),
                    // DYAD_TASKS_DATABASE_URL / DYAD_GAIT_DATABASE_URL, else SQLite in DIR.
                    tasks_database_url: None,
                    gait_database_url: None,
                }
                .with_tokens()?,
            )
            .await?;
            for (name, addr) in &p.addrs {
                println!("{name:<14} {addr}");
            }
            if p.records_url.starts_with("postgres") {
                println!("records db     PostgreSQL (the URL is not printed)");
            } else {
                println!("records db     {}", p.records_url);
            }
            for (i, a) in p.assessment_replicas.iter().enumerate().skip(1) {
                println!("{:<14} {a}", format!("assessment-{}", i + 1));
            }
            for (i, a) in p.device_replicas.iter().enumerate().skip(1) {
                println!("{:<14} {a}", format!("device-sim-{}", i + 1));
            }
            for (i, a) in p.gait_replicas.iter().enumerate().skip(1) {
                println!("{:<14} {a}", format!("gait-{}", i + 1));
            }
            for (i, a) in p.tasks_replicas.iter().enumerate().skip(1) {
                println!("{:<14} {a}", format!("task-library-{}", i + 1));
            }
            eprintln!("clinic page    {} (use a token)", p.page_url());
            println!(
                "admin token    {} (send `authorization: Bearer <token>`; more with `dyad token create`)",
                token_file.display()
            );
            if let Some(f) = addr_file {
                let json: serde_json::Map<String, serde_json::Value> = p
                    .addrs
                    .iter()
                    .map(|(k, v)| (k.to_string(), serde_json::Value::String(v.to_string())))
                    .collect();
                // Write then rename, so a reader never sees half a file.
                let tmp = f.with_extension("tmp");
                std::fs::write(&tmp, serde_json::Value::Object(json).to_string())?;
                std::fs::rename(&tmp, &f)?;
            }
            println!("ready; Ctrl-C stops");
            tokio::select! {
                r = p.wait_any() => r,
                _ = dyad_kit::server::shutdown_signal() => p.stop().await,
            }
        }
        Command::Demo {
            data_dir,
            participant,
            group,
            fma,
            repetitions,
            seed,
            haptics,
        } => demo::run(demo::DemoOptions {
            data_dir,
            participant_code: participant,
            group,
            ue_fma: fma,
            repetitions,
            seed,
            haptics,
        })
        .await
        .map(|_| ()),
        Command::Session { command } => session::run(command).await,
        Command::Records { command } => records(command).await,
        Command::Simulate(_)
        | Command::Score(_)
        | Command::Stats { .. }
        | Command::Tasks { .. }
        | Command::Gait { .. }
        | Command::Comms { .. }
        | Command::Token { .. } => {
            anyhow::bail!("this command runs outside the async runtime")
        }
        Command::Healthcheck {
            addr,
            service,
            timeout_ms,
            tls,
        } => match healthcheck_tls(
            addr,
            &service,
            Duration::from_millis(timeout_ms),
            tls.load()?.client.as_deref(),
        )
        .await
        {
            Ok(()) => {
                println!("SERVING");
                Ok(())
            }
            Err(e) => {
                eprintln!("not serving: {e:#}");
                std::process::exit(1);
            }
        },
    }
}

/// A `HOST:PORT` (a name such as `records:50053` in a container network, or an address),
/// resolved once at start-up to its first address.
fn resolve(flag: &str, host_port: &str) -> anyhow::Result<SocketAddr> {
    use std::net::ToSocketAddrs;
    host_port
        .to_socket_addrs()
        .map_err(|e| anyhow::anyhow!("{flag} {host_port}: {e}"))?
        .next()
        .ok_or_else(|| anyhow::anyhow!("{flag} {host_port}: no address"))
}

/// Every address of every HOST:PORT in `list`, each once, in order: a name with several
/// addresses (a scaled compose service) gives them all.
fn resolve_all(flag: &str, list: &[String]) -> anyhow::Result<Vec<SocketAddr>> {
    use std::net::ToSocketAddrs;
    let mut out: Vec<SocketAddr> = Vec::new();
    for host_port in list {
        let host_port = host_port.trim();
        let addrs = host_port
            .to_socket_addrs()
            .map_err(|e| anyhow::anyhow!("{flag} {host_port}: {e}"))?;
        let mut any = false;
        for a in addrs {
            any = true;
            if !out.contains(&a) {
                out.push(a);
            }
        }
        if !any {
            anyhow::bail!("{flag} {host_port}: no address");
        }
    }
    Ok(out)
}

fn print_json(v: &serde_json::Value) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string_pretty(v)?);
    Ok(())
}

/// Asks `grpc.health.v1.Health/Check` at `addr` (plaintext).
pub async fn healthcheck(addr: SocketAddr, service: &str, timeout: Duration) -> anyhow::Result<()> {
    healthcheck_tls(addr, service, timeout, None).await
}

/// Asks `grpc.health.v1.Health/Check` at `addr`, over TLS with `tls`.
pub async fn healthcheck_tls(
    addr: SocketAddr,
    service: &str,
    timeout: Duration,
    tls: Option<&dyad_kit::tls::ClientTls>,
) -> anyhow::Result<()> {
    use tonic_health::pb::{
        HealthCheckRequest, health_check_response::ServingStatus, health_client::HealthClient,
    };
    let channel = dyad_kit::client::connect(addr, timeout, tls).await?;
    let status = HealthClient::new(channel)
        .check(HealthCheckRequest {
            service: service.to_string(),
        })
        .await?
        .into_inner()
        .status;
    if status == ServingStatus::Serving as i32 {
        Ok(())
    } else {
        anyhow::bail!(
            "status {}",
            ServingStatus::try_from(status)
                .map(|s| s.as_str_name())
                .unwrap_or("unknown")
        )
    }
}

/// `dyad records`: export as records does it; erasure also removes what the gateway keeps of
/// the participant in the same data directory, and prints one JSON object for both.
async fn records(command: dyad_records::cli::Command) -> anyhow::Result<()> {
    match command {
        dyad_records::cli::Command::Erase(a) => {
            let mut erased = dyad_records::cli::erase_json(&a).await?;
            let g = clinic::erase_offline(&a.data_dir, &a.participant).await?;
            erased["gateway_sessions"] = g.sessions.into();
            erased["gateway_steps"] = g.steps.into();
            erased["report_files"] = g.report_files.into();
            println!("{erased}");
            Ok(())
        }
        other => dyad_records::cli::run(other).await,
    }
}
