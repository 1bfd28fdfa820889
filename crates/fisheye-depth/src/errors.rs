//! Printing an error with its causes. Every library error says only what went wrong at its own
//! level and keeps the error beneath it as `source()`; [`chain`] writes the whole story on one
//! line, as the binary prints anyhow's chain with `{:#}`.

use std::error::Error;
use std::fmt;

/// The most causes [`Chain`] writes; a longer chain ends with "…" (a defence against a cycle).
const MAX_CAUSES: usize = 16;

/// An error and its causes, displayed as "error: cause: cause".
pub struct Chain<'a>(&'a (dyn Error + 'a));

/// The error and its causes, for a log line: `tracing::warn!(error = %chain(&error), "...")`.
pub fn chain<'a>(error: &'a (dyn Error + 'a)) -> Chain<'a> {
    Chain(error)
}

impl fmt::Display for Chain<'_> {
    fn fmt(&self, formatter: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(formatter, "{}", self.0)?;
        let mut cause = self.0.source();
        for _ in 0..MAX_CAUSES {
            let Some(error) = cause else {
                return Ok(());
            };
            write!(formatter, ": {error}")?;
            cause = error.source();
        }
        if cause.is_some() {
            write!(formatter, ": …")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("{path}: cannot read")]
    struct ReadError {
        path: &'static str,
        #[source]
        error: std::io::Error,
    }

    #[test]
    fn writes_every_cause_once() {
        let error = ReadError {
            path: "rig.toml",
            error: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        };
        assert_eq!(
            chain(&error).to_string(),
            "rig.toml: cannot read: no such file"
        );
        assert_eq!(error.to_string(), "rig.toml: cannot read");
    }

    #[derive(Debug)]
    struct Endless;

    impl fmt::Display for Endless {
        fn fmt(&self, formatter: &mut fmt::Formatter<'_>) -> fmt::Result {
            formatter.write_str("again")
        }
    }

    impl Error for Endless {
        fn source(&self) -> Option<&(dyn Error + 'static)> {
            Some(&Endless)
        }
    }

    #[test]
    fn a_cycle_of_causes_ends() {
        let text = chain(&Endless).to_string();
        assert_eq!(text.matches("again").count(), MAX_CAUSES + 1);
        assert!(text.ends_with(": …"), "{text}");
    }
}
