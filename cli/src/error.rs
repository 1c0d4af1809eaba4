//! The command line's one error type: whatever a command fails with, printed with each
//! cause once.

/// A failed command: the library error (or a message) that stopped it.
pub type Error = Box<dyn std::error::Error>;

/// The lines `main` prints for an error: `error: <message>`, then each cause in its
/// chain whose text the lines above do not already say (a transparent or formatted
/// wrapper repeats its source's text; printing it again would say everything twice).
pub fn report(e: &(dyn std::error::Error + 'static)) -> Vec<String> {
    let mut said = e.to_string();
    let mut lines = vec![format!("error: {said}")];
    let mut source = e.source();
    while let Some(s) = source {
        let text = s.to_string();
        if !said.contains(&text) {
            lines.push(format!("  caused by: {text}"));
            said.push('\n');
            said.push_str(&text);
        }
        source = s.source();
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("cannot read {path}: {source}")]
    struct Read {
        path: &'static str,
        #[source]
        source: std::io::Error,
    }

    #[derive(Debug, thiserror::Error)]
    #[error("model bad: checksum")]
    struct Inner;

    #[derive(Debug, thiserror::Error)]
    #[error("opening the model failed")]
    struct Outer(#[source] Inner);

    #[test]
    fn a_cause_already_in_the_message_is_not_repeated() {
        let e = Read {
            path: "x.json",
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "No such file"),
        };
        assert_eq!(report(&e), ["error: cannot read x.json: No such file"]);
    }

    #[test]
    fn a_cause_the_message_does_not_say_is_printed_once() {
        assert_eq!(
            report(&Outer(Inner)),
            [
                "error: opening the model failed",
                "  caused by: model bad: checksum"
            ]
        );
    }
}
