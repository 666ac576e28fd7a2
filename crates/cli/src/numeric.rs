//! Numeric flags: a value that looks like a negative number or a flag
//! (`--views -5`, `--tolerance -inf`) is taken as the flag's value, so that
//! the flag's own check names it and says what it expects, instead of
//! clap's tip to write `-- -5` (which does not work for a flag).
//!
//! [`numeric_flags`] is applied to the whole command tree once, so every
//! command's numeric flags follow it, including ones added later. A flag
//! with clap's default parser for its type gets one of ours (a whole
//! number, 0 or more; a finite number, 0 or more); a flag with a parser of
//! its own (`value_parser = ...`) keeps it.

use std::any::TypeId;

use clap::builder::ValueParser;
use clap::{Arg, Command};

/// Applies the rule of this module to every argument of `cmd` and of its
/// subcommands.
pub(crate) fn numeric_flags(cmd: Command) -> Command {
    cmd.mut_args(numeric_arg).mut_subcommands(numeric_flags)
}

/// Our parser for the values `parser` gives, when they are numbers.
fn parser_for(parser: &ValueParser) -> Option<ValueParser> {
    let id = parser.type_id();
    let is = |t: TypeId| id == t;
    Some(if is(TypeId::of::<u8>()) {
        whole::<u8>(u8::MAX.into())
    } else if is(TypeId::of::<u16>()) {
        whole::<u16>(u16::MAX.into())
    } else if is(TypeId::of::<u32>()) {
        whole::<u32>(u32::MAX.into())
    } else if is(TypeId::of::<u64>()) {
        whole::<u64>(u64::MAX.into())
    } else if is(TypeId::of::<usize>()) {
        whole::<usize>(usize::MAX as u128)
    } else if is(TypeId::of::<f64>()) {
        ValueParser::new(non_negative)
    } else {
        return None;
    })
}

fn numeric_arg(arg: Arg) -> Arg {
    if !arg.get_action().takes_values() || arg.is_positional() {
        return arg;
    }
    let Some(ours) = parser_for(arg.get_value_parser()) else {
        return arg;
    };
    let default = has_default_parser(arg.get_value_parser());
    let arg = arg.allow_hyphen_values(true);
    if default { arg.value_parser(ours) } else { arg }
}

/// Whether `parser` is clap's default for its number type: it refuses a
/// word with the standard library's message ("invalid digit found in
/// string", "invalid float literal"), where a parser of our own says what
/// it expects.
fn has_default_parser(parser: &ValueParser) -> bool {
    let probe = Command::new("probe")
        .no_binary_name(true)
        .arg(Arg::new("v").long("v").value_parser(parser.clone()));
    match probe.try_get_matches_from(["--v", "x"]) {
        Ok(_) => false,
        Err(e) => {
            let text = e.to_string();
            text.contains("invalid digit found in string") || text.contains("invalid float literal")
        }
    }
}

/// A whole number from 0 to `max`.
fn whole<T>(max: u128) -> ValueParser
where
    T: std::str::FromStr + Clone + Send + Sync + 'static,
{
    ValueParser::new(move |s: &str| -> Result<T, String> {
        s.parse::<T>().map_err(|_| match s.parse::<i128>() {
            Ok(v) if v < 0 => format!("expected a whole number, 0 or more, got `{s}`"),
            Ok(_) => format!("expected a whole number from 0 to {max}, got `{s}`"),
            Err(_) => format!("expected a whole number, 0 or more, got `{s}`"),
        })
    })
}

/// A finite number, 0 or more (the default for a number flag: none of
/// ours means anything below 0, or infinite).
fn non_negative(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("expected a finite number, 0 or more, got `{s}`")),
    }
}

/// A match tolerance in pixels: finite and greater than 0.
pub(crate) fn positive_px(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!(
            "expected a finite number of pixels greater than 0, got `{s}`"
        )),
    }
}

/// Longest budget accepted, ms (a day: longer is no budget at all).
const MAX_BUDGET_MS: f64 = 86_400_000.0;

/// A positive number of milliseconds, at most [`MAX_BUDGET_MS`].
pub(crate) fn positive_ms(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= MAX_BUDGET_MS => Ok(v),
        _ => Err(format!(
            "expected a number of milliseconds in (0, {MAX_BUDGET_MS:.0}], got `{s}`"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every flag of `cmd` (and its subcommands) whose value is a number,
    /// with the words that lead to it.
    fn numeric(cmd: &Command, path: &[String], out: &mut Vec<(Vec<String>, String)>) {
        for arg in cmd.get_arguments() {
            let takes = arg.get_action().takes_values() && !arg.is_positional();
            if takes && parser_for(arg.get_value_parser()).is_some() {
                let long = arg.get_long().expect("numeric flags are long");
                out.push((path.to_vec(), format!("--{long}")));
            }
        }
        for sub in cmd.get_subcommands() {
            let mut p = path.to_vec();
            p.push(sub.get_name().to_string());
            numeric(sub, &p, out);
        }
    }

    #[test]
    fn every_numeric_flag_names_itself_and_its_expectation_for_a_negative_value() {
        let cmd = crate::command();
        let mut flags = Vec::new();
        numeric(&cmd, &["itertag".to_string()], &mut flags);
        assert!(flags.len() > 20, "{flags:?}");
        for (words, flag) in flags {
            for bad in ["-5", "-inf", "NaN"] {
                let mut line = words.clone();
                line.extend([flag.clone(), bad.to_string()]);
                let e = match crate::command().try_get_matches_from(&line) {
                    Err(e) => e,
                    Ok(_) => panic!("{line:?} accepted"),
                };
                let text = e.to_string();
                assert_eq!(
                    e.kind(),
                    clap::error::ErrorKind::ValueValidation,
                    "{line:?}: {text}"
                );
                assert!(
                    text.contains(&flag) && text.contains("expected"),
                    "{line:?}: {text}"
                );
                assert!(!text.contains("-- "), "{line:?}: {text}");
            }
        }
    }

    #[test]
    fn our_parsers_say_what_they_expect() {
        let e = crate::command()
            .try_get_matches_from(["itertag", "synth", "--images", "-5"])
            .expect_err("refused");
        let text = e.to_string();
        assert!(
            text.contains("--images")
                && text.contains("expected a whole number, 0 or more, got `-5`"),
            "{text}"
        );
        assert!(positive_px("0").is_err() && positive_px("NaN").is_err());
        assert!(positive_px("-1").is_err() && positive_px("inf").is_err());
        assert_eq!(positive_px("2.5"), Ok(2.5));
        assert_eq!(non_negative("0"), Ok(0.0));
        // A parser of the flag's own is kept.
        let custom = ValueParser::new(crate::numeric::positive_ms);
        assert!(!has_default_parser(&custom));
        assert!(has_default_parser(&clap::value_parser!(usize).into()));
    }
}
