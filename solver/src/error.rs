//! Diagnostics: every user-facing error names the file, the field (or line) and the bad value.

use std::fmt;
use std::path::{Path, PathBuf};

/// One problem found in an input (case file, mesh file) or during a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Diagnostic {
    /// The file the problem is in (case or mesh), if any.
    pub file: Option<PathBuf>,
    /// Where in the file: a dotted field path (`materials.brain.nu`) or `line 12`.
    pub location: Option<String>,
    /// What is wrong, including the offending value.
    pub message: String,
    /// An optional suggestion ("did you mean ...", "reduce dt_safety ...").
    pub hint: Option<String>,
    /// What the problem is, where that decides the CLI's exit status whatever the command.
    pub kind: Kind,
}

/// The class of a [`Diagnostic`] that fixes the exit status (otherwise the command's default).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Kind {
    /// The command's default (2 for loading and checking, 3 for a stopped run).
    #[default]
    Default,
    /// Invalid input found when a run starts (exit status 2): nothing was written.
    Input,
    /// An output could not be written (exit status 4).
    Output,
}

impl Diagnostic {
    pub fn new(message: impl Into<String>) -> Self {
        Diagnostic { file: None, location: None, message: message.into(), hint: None, kind: Kind::Default }
    }
    pub fn in_file(mut self, file: impl AsRef<Path>) -> Self {
        self.file = Some(file.as_ref().to_path_buf());
        self
    }
    pub fn at(mut self, location: impl Into<String>) -> Self {
        self.location = Some(location.into());
        self
    }
    pub fn at_line(self, line: usize) -> Self {
        self.at(format!("line {line}"))
    }
    pub fn hint(mut self, hint: impl Into<String>) -> Self {
        self.hint = Some(hint.into());
        self
    }
    /// "`path`: cannot write: `e`", marked as an output failure (exit status 4).
    pub fn unwritable(path: &Path, e: impl fmt::Display) -> Self {
        Diagnostic { kind: Kind::Output, ..Diagnostic::new(format!("{}: cannot write: {e}", path.display())) }
    }
    /// Mark as invalid input found when a run starts (exit status 2).
    pub fn input(mut self) -> Self {
        self.kind = Kind::Input;
        self
    }
}

/// Longest run of non-blank characters a message echoes whole (a key or value from the input).
pub const MAX_ECHOED_WORD: usize = 80;

/// `s` with every run of non-blank characters longer than [`MAX_ECHOED_WORD`] cut to its first
/// and last 32 characters around "…(N characters)…", so that an echoed megabyte key or value
/// stays one readable line.
pub fn shorten_long_words(s: &str) -> std::borrow::Cow<'_, str> {
    if !s.split_whitespace().any(|w| w.chars().count() > MAX_ECHOED_WORD) {
        return std::borrow::Cow::Borrowed(s);
    }
    let mut out = String::with_capacity(s.len().min(4096));
    let mut word = String::new();
    let flush = |word: &mut String, out: &mut String| {
        let n = word.chars().count();
        if n > MAX_ECHOED_WORD {
            let head: String = word.chars().take(32).collect();
            let tail: String = word.chars().skip(n - 32).collect();
            out.push_str(&format!("{head}…({n} characters)…{tail}"));
        } else {
            out.push_str(word);
        }
        word.clear();
    };
    for ch in s.chars() {
        if ch.is_whitespace() {
            flush(&mut word, &mut out);
            out.push(ch);
        } else {
            word.push(ch);
        }
    }
    flush(&mut word, &mut out);
    std::borrow::Cow::Owned(out)
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (&self.file, &self.location) {
            (Some(file), Some(loc)) => write!(f, "{}: {}: ", file.display(), shorten_long_words(loc))?,
            (Some(file), None) => write!(f, "{}: ", file.display())?,
            (None, Some(loc)) => write!(f, "{}: ", shorten_long_words(loc))?,
            (None, None) => {}
        }
        write!(f, "{}", shorten_long_words(&self.message))?;
        if let Some(h) = &self.hint {
            write!(f, " (hint: {})", shorten_long_words(h))?;
        }
        Ok(())
    }
}

/// A list of diagnostics: validation reports all problems it finds, not only the first.
#[derive(Debug, Clone, PartialEq)]
pub struct Error {
    pub diagnostics: Vec<Diagnostic>,
}

impl Error {
    pub fn one(d: Diagnostic) -> Self {
        Error { diagnostics: vec![d] }
    }
    pub fn msg(message: impl Into<String>) -> Self {
        Error::one(Diagnostic::new(message))
    }
    /// An output could not be written ([`Diagnostic::unwritable`]).
    pub fn unwritable(path: &Path, e: impl fmt::Display) -> Self {
        Error::one(Diagnostic::unwritable(path, e))
    }
    /// The CLI's exit status for this error: 4 when an output could not be written, 2 for
    /// invalid input found when a run started, else `otherwise` (what the command's failure
    /// means: 2 invalid input, 3 a stopped run).
    pub fn exit_status(&self, otherwise: u8) -> u8 {
        if self.diagnostics.iter().any(|d| d.kind == Kind::Output) {
            4
        } else if self.diagnostics.iter().any(|d| d.kind == Kind::Input) {
            2
        } else {
            otherwise
        }
    }
    /// True if any diagnostic's text contains `needle` (used by tests).
    pub fn mentions(&self, needle: &str) -> bool {
        self.diagnostics.iter().any(|d| d.to_string().contains(needle))
    }
}

impl From<Diagnostic> for Error {
    fn from(d: Diagnostic) -> Self {
        Error::one(d)
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, d) in self.diagnostics.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "error: {d}")?;
        }
        Ok(())
    }
}

impl std::error::Error for Error {}

pub type Result<T> = std::result::Result<T, Error>;

/// Collects diagnostics during validation, so that all problems are reported at once.
#[derive(Debug, Default)]
pub struct Collector {
    pub diagnostics: Vec<Diagnostic>,
}

impl Collector {
    pub fn push(&mut self, d: Diagnostic) {
        self.diagnostics.push(d);
    }
    pub fn is_empty(&self) -> bool {
        self.diagnostics.is_empty()
    }
    pub fn finish(self) -> Result<()> {
        if self.diagnostics.is_empty() {
            Ok(())
        } else {
            Err(Error { diagnostics: self.diagnostics })
        }
    }
}
