//! How a process of a run tells its supervisor that restarting it cannot help.
//!
//! `launch` restarts a child that crashes, with back-off, up to a limit per minute: right for
//! a crash that a fresh start may not meet again (a killed process, a lost peer), wrong for an
//! error in what the child was given — a run file that does not parse, an actor id the run
//! has no place for, a credentials file that is not one — which every restart meets again.
//! Such a child exits with [`CONFIG_ERROR`] (78, `EX_CONFIG` of BSD's `sysexits.h`), and
//! `launch` stops at its first such exit with the child's message instead of restarting it.
//! `launch` itself exits with the same code when it, or one of its children, refused a
//! configuration, so a supervisor above it can tell too.
//!
//! An error is a configuration error when its chain holds a [`ConfigError`] or a
//! [`crate::runfile::RunFileError`].

use std::error::Error;
use std::process::ExitCode;

/// Exit code of a process that refused its configuration (`EX_CONFIG`): restarting it with
/// the same arguments and files fails the same way.
pub const CONFIG_ERROR: u8 = 78;

/// An error in what a process was given (arguments, files), not in its running: it recurs on
/// every restart. Its message names the thing that is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

/// Whether `e` or any error in its chain of sources is a configuration error.
pub fn is_config_error(e: &(dyn Error + 'static)) -> bool {
    let mut next = Some(e);
    while let Some(err) = next {
        if err.is::<ConfigError>() || err.is::<crate::runfile::RunFileError>() {
            return true;
        }
        next = err.source();
    }
    false
}

/// The exit code for a process that ends with `e`: [`CONFIG_ERROR`] for a configuration
/// error, else 1.
pub fn code_for(e: &(dyn Error + 'static)) -> u8 {
    if is_config_error(e) { CONFIG_ERROR } else { 1 }
}

/// [`code_for`] as the `ExitCode` a `main` returns.
pub fn exit_code_for(e: &(dyn Error + 'static)) -> ExitCode {
    ExitCode::from(code_for(e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("{context}")]
    struct Wrapped {
        context: &'static str,
        #[source]
        source: Box<dyn Error + Send + Sync>,
    }

    #[test]
    fn a_configuration_error_is_found_under_any_context_and_others_are_not() {
        let direct = ConfigError("--actor-id 7: no such actor".into());
        assert!(is_config_error(&direct));
        assert_eq!(code_for(&direct), CONFIG_ERROR);
        let wrapped = Wrapped {
            context: "starting the actor",
            source: Box::new(Wrapped {
                context: "checking the id",
                source: Box::new(direct),
            }),
        };
        assert!(is_config_error(&wrapped));
        let runfile =
            crate::runfile::RunFile::parse("[run]\n", std::path::Path::new("r.toml")).unwrap_err();
        assert!(is_config_error(&runfile), "{runfile}");
        let io = std::io::Error::other("connection refused");
        assert!(!is_config_error(&io));
        assert_eq!(code_for(&io), 1);
        let wrapped_io = Wrapped {
            context: "connecting",
            source: Box::new(io),
        };
        assert!(!is_config_error(&wrapped_io));
    }
}
