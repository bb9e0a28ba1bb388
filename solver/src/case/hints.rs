//! "Did you mean" hints, line numbers and range checks for the case validators.

use super::*;

/// Edit distance with adjacent transpositions counted as one edit (optimal string alignment), for
/// "did you mean" hints: `hex8_iu` is one edit from `hex8_ui`, two from `hex8_ps`.
pub(super) fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().collect();
    let b: Vec<char> = b.chars().collect();
    let mut prev2: Vec<usize> = Vec::new();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, &ca) in a.iter().enumerate() {
        let mut cur = vec![i + 1];
        for (j, &cb) in b.iter().enumerate() {
            let mut d = (prev[j] + usize::from(ca != cb)).min(prev[j + 1] + 1).min(cur[j] + 1);
            if i > 0 && j > 0 && ca == b[j - 1] && a[i - 1] == cb {
                d = d.min(prev2[j - 1] + 1);
            }
            cur.push(d);
        }
        prev2 = std::mem::replace(&mut prev, cur);
    }
    prev[b.len()]
}

/// The closest candidate to `word`, if it is close enough to be a likely misspelling.
pub fn did_you_mean<'a>(word: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<String> {
    candidates
        .into_iter()
        .map(|c| (edit_distance(word, c), c))
        .filter(|(d, c)| *d <= 2.max(c.len() / 3))
        .min()
        .map(|(_, c)| format!("did you mean `{c}`?"))
}

/// Add a "did you mean" hint to serde's "unknown field `x`, expected one of `a`, `b`" (or
/// "unknown variant") messages.
pub(super) fn hint_for_serde_message(msg: &str) -> Option<String> {
    let start =
        msg.find("unknown field `").map(|i| i + 15).or_else(|| msg.find("unknown variant `").map(|i| i + 17))?;
    let rest = &msg[start..];
    let word = &rest[..rest.find('`')?];
    let expected = &msg[msg.find("expected")?..];
    let candidates: Vec<&str> = expected.split('`').skip(1).step_by(2).collect();
    did_you_mean(word, candidates)
}

pub(super) fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].bytes().filter(|&b| b == b'\n').count() + 1
}

pub(super) fn in_range(c: &mut Collector, file: &Path, field: &str, v: f64, ok: bool, what: &str) {
    if !ok {
        c.push(Diagnostic::new(format!("{field} = {v} is out of range: {what}")).in_file(file).at(field.to_string()));
    }
}
