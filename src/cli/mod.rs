//! The command line: one file per verb, each with its arguments and its `execute`.

mod args;
mod bench;
mod efficiency;
mod error;
mod estimate;
mod experiment;
mod merge;
mod plan;
mod protocol;
mod run;
mod service;
mod sim;
mod worker;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Fisher-information receding-horizon estimation of signal-strength models.
#[derive(Debug, Parser)]
#[command(name = "fimrh", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// One realization in process; writes trajectory.csv, estimates.csv, truth.csv,
    /// measurements.csv, summary.json.
    Sim(sim::SimArgs),
    /// Every method over every realization; writes runs.csv, costs.csv, timing.csv, figures
    /// and report.md. A config with [team_experiment] sweeps team sizes, coordination schemes
    /// and budgets instead.
    Experiment(experiment::ExperimentArgs),
    /// The estimator against the Cramér–Rao bound: the trajectory of `sim` fixed, its noise
    /// redrawn and each draw refitted; writes efficiency.csv and report.md.
    Efficiency(efficiency::EfficiencyArgs),
    /// Merge the partial folders of `experiment --shard K/N` (all N shards) into the result
    /// files, figures and report of the whole sweep.
    Merge(merge::MergeArgs),
    /// One planning step from a JSON problem file; prints {"cost": …, "moves": […]}.
    Plan(plan::PlanArgs),
    /// The multi-process runtime: world, estimator, planner coordinator and N workers over
    /// iceoryx2; writes the same files as `sim`.
    Run(run::RunArgs),
    /// A planner worker on another host: joins a run's pool over the network (`[pool]` of the
    /// run's config) and searches the jobs it is dealt.
    Worker(worker::WorkerArgs),
    /// One process of the runtime (started by `run`, or by hand in its own terminal).
    Service {
        #[command(subcommand)]
        role: service::ServiceCommand,
    },
    /// Measure the runtime: `ipc` latency, `runtime` step overhead and pool speedup.
    Bench {
        #[command(subcommand)]
        bench: bench::Bench,
    },
    /// Print the embedded default configuration (config/paper.toml).
    Config,
    /// Fit the model to a recorded flight (a CSV of measurements), no planner; writes
    /// estimates.csv, final.csv (with CRLB standard deviations) and figures.
    Estimate(estimate::EstimateArgs),
    /// The wire protocol for clients in other languages: `layout` prints it as JSON.
    Protocol {
        #[command(subcommand)]
        what: protocol::Protocol,
    },
}

/// Parse, run, and turn the outcome into an exit code.
pub fn main() -> ExitCode {
    use std::io::IsTerminal as _;
    // Log records go out whole and prefixed, like every other message ([`fimrh_run::say`]).
    tracing_subscriber::fmt()
        .with_writer(|| fimrh_run::say::Stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,zenoh=error")),
        )
        .init();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            // clap prints help/version to stdout (exit 0) and usage errors to stderr (exit 2).
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
        }
    };
    fimrh_run::say::set_who(&who(&cli.command));
    let outcome = match cli.command {
        Command::Sim(a) => a.execute(),
        Command::Experiment(a) => a.execute(),
        Command::Efficiency(a) => a.execute(),
        Command::Merge(a) => a.execute(),
        Command::Plan(a) => a.execute(),
        Command::Run(a) => a.execute(),
        Command::Service { role } => role.execute(),
        Command::Worker(a) => a.execute(),
        Command::Bench { bench } => bench.execute(),
        Command::Estimate(a) => a.execute(),
        Command::Protocol { what } => what.execute(),
        Command::Config => fimrh_run::say::stdout(fimrh_core::config::PAPER_TOML)
            .map_err(|e| error::CliError::Failed(anyhow::anyhow!("cannot write the config: {e}"))),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            fimrh_run::say!("error: {e}");
            ExitCode::from(e.code())
        }
    }
}

/// The name that starts every message of this process: the role of a service process, `fimrh
/// run` for the launcher, `fimrh` otherwise.
fn who(command: &Command) -> String {
    match command {
        Command::Run(_) => "fimrh run".into(),
        Command::Service { role } => role.name(),
        Command::Worker(_) => "remote worker".into(),
        _ => "fimrh".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fimrh_core::config::{Config, NoWorkers, PipelineCpu, Wait};
    use fimrh_launch::{child_args, Role};
    use fimrh_run::RunContext;

    /// The context a child process builds from the arguments the launcher gives it.
    fn parsed(args: &[String]) -> (service::ServiceCommand, RunContext) {
        let cli = Cli::try_parse_from(std::iter::once("fimrh".to_string()).chain(args.to_vec()))
            .unwrap_or_else(|e| panic!("{args:?}: {e}"));
        let Command::Service { role } = cli.command else {
            panic!("not a service: {args:?}");
        };
        let ctx = match &role {
            service::ServiceCommand::World(a)
            | service::ServiceCommand::Estimator(a)
            | service::ServiceCommand::Gateway(a) => a.process.context(&a.run_id),
            service::ServiceCommand::Coordinator { args, .. }
            | service::ServiceCommand::Worker { args, .. } => args.process.context(&args.run_id),
            service::ServiceCommand::Echo { .. } => panic!("echo"),
        };
        (role, ctx.expect("context"))
    }

    /// Every process the launcher starts rebuilds the launcher's own context from the run
    /// folder's config.toml and its few arguments: the same config (`[runtime]` included), run
    /// id and folder, and the realization where the role uses it.
    #[test]
    fn child_arguments_round_trip_to_the_launchers_context() {
        let dir = std::env::temp_dir().join(format!("fimrh-cli-args-{}", std::process::id()));
        let mut config = Config::paper();
        config.realizations = 5;
        config.seed = 99;
        config.steps = 17;
        let r = &mut config.runtime;
        r.wait = Wait::Event;
        r.timeout_s = 12.5;
        r.workers = 3;
        r.worker_threads = 2;
        r.on_no_workers = NoWorkers::Stop;
        r.pipeline_cpu = PipelineCpu::None;
        r.pin_pool = false;
        r.restart_workers = false;
        let ctx = RunContext {
            run_id: "round-trip".into(),
            config,
            realization: 4,
            out: dir.clone(),
        };
        // What the launcher writes before it starts anything.
        let text = toml::to_string(&ctx.config).expect("encode");
        fimrh_run::dir::write_atomic(&dir, fimrh_run::dir::CONFIG, &text).expect("write");
        for role in Role::all(3) {
            let (parsed_role, got) = parsed(&child_args(role, &ctx, Some(0)));
            assert_eq!(got.config, ctx.config, "{role}: config");
            assert_eq!((&got.run_id, &got.out), (&ctx.run_id, &ctx.out), "{role}");
            match (role, parsed_role) {
                (Role::World, service::ServiceCommand::World(_))
                | (Role::Coordinator, service::ServiceCommand::Coordinator { workers: None, .. }) =>
                {
                    assert_eq!(got.realization, ctx.realization, "{role}: realization");
                }
                (Role::Estimator, service::ServiceCommand::Estimator(_)) => {}
                (
                    Role::Worker(k),
                    service::ServiceCommand::Worker {
                        index,
                        threads: None,
                        cpu,
                        ..
                    },
                ) => assert_eq!((index, cpu), (k, Some(0)), "{role}"),
                (role, other) => panic!("{role} parsed as {other:?}"),
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
