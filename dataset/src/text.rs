//! Text that came from a file phasebench did not write (an embedder spec in a result file, a
//! name in a LeRobot dataset's metadata), made safe to print: data, never an instruction to a
//! terminal.

use std::borrow::Cow;

/// `s` as it may be printed to a terminal or a log: unchanged when every character prints as
/// itself, otherwise escaped as Rust's `{:?}` escapes a string's contents (control characters,
/// terminal escape sequences, bidirectional overrides and other invisible characters become
/// `\n`, `\u{1b}`, `\u{202e}`, ...), so that what a reader sees is what the file holds.
pub fn printable(s: &str) -> Cow<'_, str> {
    // `escape_debug` also escapes quotes and backslashes, which print as themselves.
    let plain = s
        .chars()
        .all(|c| matches!(c, '"' | '\'' | '\\') || c.escape_debug().len() == 1);
    if plain {
        Cow::Borrowed(s)
    } else {
        Cow::Owned(s.escape_debug().to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::printable;

    #[test]
    fn printable_text_is_unchanged_and_invisible_characters_are_escaped() {
        for s in [
            "tcn:models/x",
            "external:python3 a.py \"b\" c\\d",
            "größe 5 µm",
            "",
        ] {
            assert_eq!(printable(s), s);
        }
        assert_eq!(
            printable("tcn:x\n  ok\u{1b}[2J\u{202e}"),
            "tcn:x\\n  ok\\u{1b}[2J\\u{202e}"
        );
        assert_eq!(printable("a\tb\rc\0"), "a\\tb\\rc\\0");
    }
}
