//! `mmdegat gradcheck`: runs the autodiff engine's suite of named gradient checks
//! ([`crate::autodiff::checks::suite`]) and prints one line per check.

use crate::autodiff::checks::suite;
use crate::autodiff::GradCheck;

use super::CliError;

/// Options of `mmdegat gradcheck`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Only run checks whose name contains this text.
    #[arg(long)]
    pub filter: Option<String>,
}

/// Runs the suite; fails (non-zero exit) if any check fails.
pub fn run(args: &Args) -> Result<(), CliError> {
    let checker = GradCheck::default();
    println!(
        "gradient checks: central differences in f64, eps {:e}, pass when |a - n| <= {:e} + {:e} |n|",
        checker.eps, checker.atol, checker.rtol
    );
    let mut failed = Vec::new();
    let mut ran = 0;
    for case in suite() {
        if args.filter.as_deref().is_some_and(|f| !case.name.contains(f)) {
            continue;
        }
        ran += 1;
        match checker.run(&case.f, &case.inputs) {
            Ok(report) => {
                let mark = if report.passed() { "ok  " } else { "FAIL" };
                println!("{mark} {:<42} {report}", case.name);
                if !report.passed() {
                    failed.push(case.name);
                }
            }
            Err(e) => {
                println!("FAIL {:<42} error: {e}", case.name);
                failed.push(case.name);
            }
        }
    }
    println!("{} passed, {} failed", ran - failed.len(), failed.len());
    if failed.is_empty() {
        Ok(())
    } else {
        Err(CliError::Check(format!("gradient check failed for: {}", failed.join(", "))))
    }
}
