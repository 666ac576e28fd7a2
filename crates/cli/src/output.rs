//! Outputs checked before the work starts (see [`itertag_core::outputs`]):
//! nothing a run reads is overwritten, nothing of another kind is
//! replaced, and an unwritable path fails at once instead of after a whole
//! batch.

use anyhow::Result;
use itertag_core::CoreError;
pub(crate) use itertag_core::outputs::{FileKind, FolderKind, Plan};

/// Checks `plan`: a refused output is a usage error (exit code 2, the
/// message naming the path, the flag and the rule); leftovers of
/// interrupted runs that were cleaned up are noted on stderr.
pub(crate) fn check(plan: &Plan) -> Result<()> {
    match plan.check() {
        Ok(checked) => {
            for line in checked.cleaned {
                eprintln!("note: {line}");
            }
            Ok(())
        }
        Err(e @ CoreError::Output { .. }) => {
            Err(anyhow::Error::new(crate::UsageError(e.to_string())))
        }
        Err(e) => Err(e.into()),
    }
}

/// The end of a batch: each failed file's line, then the counts, on
/// stderr (`noun` names what was counted); an error when any failed.
pub(crate) fn report_tally(
    tally: &itertag_pipeline::tally::Tally,
    noun: &str,
) -> anyhow::Result<()> {
    for line in &tally.errors {
        eprintln!("{line}");
    }
    eprintln!("{}", tally.summary(noun));
    match tally.failure(noun) {
        Some(failure) => anyhow::bail!(failure),
        None => Ok(()),
    }
}
