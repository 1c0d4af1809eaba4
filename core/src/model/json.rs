//! A strict, allocation-free JSON cursor (RFC 8259 syntax, checked): strings, sizes,
//! numbers, size arrays and objects walked key by key, with file offsets for errors. The
//! safetensors header reader ([`super::safetensors`]) and the architecture parser use it.

use crate::name::Name;
use crate::{Error, Result};

/// The most bytes the unescaped `architecture` metadata string may have.
pub(crate) const MAX_ARCH_JSON: usize = 4096;

/// A position in a JSON text; `base` is the text's offset in the file (for errors).
///
/// Public (as [`JsonCursor`](super::JsonCursor)) so that other allocation-free readers,
/// e.g. of `model.json` or of a safetensors header with tensors of any rank, share this
/// strict syntax. Errors are [`Error::InvalidWeights`] carrying the byte offset.
///
/// ```
/// use sutureformer_core::model::JsonCursor;
/// let mut c = JsonCursor::new(br#"{"a": [1, {"b": null}], "c": 0.5}"#, 0);
/// let mut c_raw = &b""[..];
/// c.object(|c, key, _| {
///     let raw = c.value()?;
///     if key == b"c" {
///         c_raw = raw;
///     }
///     Ok(())
/// })?;
/// c.end()?;
/// assert_eq!(c_raw, b"0.5");
/// # Ok::<(), sutureformer_core::Error>(())
/// ```
pub struct Cursor<'a> {
    s: &'a [u8],
    i: usize,
    base: usize,
}

/// The deepest nesting of arrays and objects that [`Cursor::value`] accepts.
pub const MAX_DEPTH: usize = 64;

impl<'a> Cursor<'a> {
    /// A cursor at the start of `s`, whose first byte is at offset `base` of its file.
    pub fn new(s: &'a [u8], base: usize) -> Self {
        Self { s, i: 0, base }
    }

    /// The file offset of the cursor.
    pub fn offset(&self) -> usize {
        self.base + self.i
    }

    fn err(&self, what: &'static str) -> Error {
        Error::InvalidWeights {
            what,
            name: Name::EMPTY,
            offset: self.offset(),
        }
    }

    fn ws(&mut self) {
        while let Some(&c) = self.s.get(self.i) {
            if matches!(c, b' ' | b'\t' | b'\n' | b'\r') {
                self.i += 1;
            } else {
                break;
            }
        }
    }

    fn peek(&mut self) -> Option<u8> {
        self.ws();
        self.s.get(self.i).copied()
    }

    fn expect(&mut self, c: u8, what: &'static str) -> Result<()> {
        if self.peek() != Some(c) {
            return Err(self.err(what));
        }
        self.i += 1;
        Ok(())
    }

    /// A string; returns its raw content (escapes validated, not decoded).
    pub fn string(&mut self) -> Result<&'a [u8]> {
        self.expect(b'"', "JSON: expected a string")?;
        let start = self.i;
        loop {
            let Some(&c) = self.s.get(self.i) else {
                return Err(self.err("JSON: unterminated string"));
            };
            match c {
                b'"' => {
                    let raw = &self.s[start..self.i];
                    self.i += 1;
                    return Ok(raw);
                }
                b'\\' => {
                    match self.s.get(self.i + 1) {
                        Some(b'"' | b'\\' | b'/' | b'b' | b'f' | b'n' | b'r' | b't') => self.i += 2,
                        Some(b'u') => {
                            let hex = self.s.get(self.i + 2..self.i + 6);
                            if !hex.is_some_and(|h| h.iter().all(u8::is_ascii_hexdigit)) {
                                return Err(self.err("JSON: bad \\u escape"));
                            }
                            self.i += 6;
                        }
                        _ => return Err(self.err("JSON: bad escape")),
                    }
                    continue;
                }
                0..=0x1f => return Err(self.err("JSON: control character in a string")),
                _ => {}
            }
            self.i += 1;
        }
    }

    /// A non-negative integer that fits `usize` (no sign, fraction or exponent).
    pub fn size(&mut self) -> Result<usize> {
        self.ws();
        let start = self.i;
        let mut v: usize = 0;
        while let Some(&c) = self.s.get(self.i) {
            if !c.is_ascii_digit() {
                break;
            }
            v = v
                .checked_mul(10)
                .and_then(|v| v.checked_add(usize::from(c - b'0')))
                .ok_or_else(|| self.err("JSON: integer too large"))?;
            self.i += 1;
        }
        let n = self.i - start;
        if n == 0 || (n > 1 && self.s[start] == b'0') {
            self.i = start;
            return Err(self.err("JSON: expected a non-negative integer"));
        }
        if matches!(self.s.get(self.i), Some(b'.' | b'e' | b'E')) {
            return Err(self.err("JSON: expected an integer"));
        }
        Ok(v)
    }

    /// Any JSON number, as `f64` (decimal digits scaled by a power of ten; enough to
    /// compare a stated constant).
    pub fn number(&mut self) -> Result<f64> {
        self.ws();
        let bad = |c: &Self| c.err("JSON: expected a number");
        let mut neg = false;
        if self.s.get(self.i) == Some(&b'-') {
            neg = true;
            self.i += 1;
        }
        let mut mant = 0.0f64;
        let mut exp10: i32 = 0;
        let int_start = self.i;
        while let Some(&c) = self.s.get(self.i).filter(|c| c.is_ascii_digit()) {
            mant = mant * 10.0 + f64::from(c - b'0');
            self.i += 1;
        }
        let n_int = self.i - int_start;
        if n_int == 0 || (n_int > 1 && self.s[int_start] == b'0') {
            return Err(bad(self));
        }
        if self.s.get(self.i) == Some(&b'.') {
            self.i += 1;
            let start = self.i;
            while let Some(&c) = self.s.get(self.i).filter(|c| c.is_ascii_digit()) {
                mant = mant * 10.0 + f64::from(c - b'0');
                exp10 = exp10.saturating_sub(1);
                self.i += 1;
            }
            if self.i == start {
                return Err(bad(self));
            }
        }
        if matches!(self.s.get(self.i), Some(b'e' | b'E')) {
            self.i += 1;
            let mut eneg = false;
            if let Some(&c @ (b'+' | b'-')) = self.s.get(self.i) {
                eneg = c == b'-';
                self.i += 1;
            }
            let start = self.i;
            let mut e: i32 = 0;
            while let Some(&c) = self.s.get(self.i).filter(|c| c.is_ascii_digit()) {
                e = e.saturating_mul(10).saturating_add(i32::from(c - b'0'));
                self.i += 1;
            }
            if self.i == start {
                return Err(bad(self));
            }
            exp10 = exp10.saturating_add(if eneg { -e } else { e });
        }
        let v = mant * libm::pow(10.0, f64::from(exp10));
        Ok(if neg { -v } else { v })
    }

    /// An array of sizes into `out`; returns how many. More than `out.len()` is an error.
    pub fn size_array(&mut self, out: &mut [usize]) -> Result<usize> {
        self.expect(b'[', "JSON: expected an array")?;
        let mut n = 0;
        if self.peek() == Some(b']') {
            self.i += 1;
            return Ok(0);
        }
        loop {
            let v = self.size()?;
            let slot = out
                .get_mut(n)
                .ok_or_else(|| self.err("JSON: array longer than allowed"))?;
            *slot = v;
            n += 1;
            match self.peek() {
                Some(b',') => self.i += 1,
                Some(b']') => {
                    self.i += 1;
                    return Ok(n);
                }
                _ => return Err(self.err("JSON: expected ',' or ']'")),
            }
        }
    }

    /// Walks an object: `member(cursor, raw key, key offset)` must consume the value.
    pub fn object(
        &mut self,
        mut member: impl FnMut(&mut Self, &'a [u8], usize) -> Result<()>,
    ) -> Result<()> {
        self.expect(b'{', "JSON: expected an object")?;
        if self.peek() == Some(b'}') {
            self.i += 1;
            return Ok(());
        }
        loop {
            self.ws();
            let at = self.offset();
            let key = self.string()?;
            self.expect(b':', "JSON: expected ':'")?;
            member(self, key, at)?;
            match self.peek() {
                Some(b',') => self.i += 1,
                Some(b'}') => {
                    self.i += 1;
                    return Ok(());
                }
                _ => return Err(self.err("JSON: expected ',' or '}'")),
            }
        }
    }

    /// Any JSON value (checked, nesting at most [`MAX_DEPTH`]); returns its raw text.
    pub fn value(&mut self) -> Result<&'a [u8]> {
        self.ws();
        let start = self.i;
        self.skip(0)?;
        Ok(&self.s[start..self.i])
    }

    fn skip(&mut self, depth: usize) -> Result<()> {
        if depth >= MAX_DEPTH {
            return Err(self.err("JSON: nested too deeply"));
        }
        match self.peek() {
            Some(b'"') => self.string().map(|_| ()),
            Some(b'{') => self.object(|c, _, _| c.skip(depth + 1)),
            Some(b'[') => {
                self.i += 1;
                if self.peek() == Some(b']') {
                    self.i += 1;
                    return Ok(());
                }
                loop {
                    self.skip(depth + 1)?;
                    match self.peek() {
                        Some(b',') => self.i += 1,
                        Some(b']') => {
                            self.i += 1;
                            return Ok(());
                        }
                        _ => return Err(self.err("JSON: expected ',' or ']'")),
                    }
                }
            }
            Some(b't' | b'f' | b'n') => {
                let rest = &self.s[self.i..];
                let word: &[u8] = match rest.first() {
                    Some(b't') => b"true",
                    Some(b'f') => b"false",
                    _ => b"null",
                };
                if !rest.starts_with(word) {
                    return Err(self.err("JSON: expected true, false or null"));
                }
                self.i += word.len();
                Ok(())
            }
            _ => self.number().map(|_| ()),
        }
    }

    /// Only whitespace may follow.
    pub fn end(&mut self) -> Result<()> {
        if self.peek().is_some() {
            return Err(self.err("JSON: trailing characters"));
        }
        Ok(())
    }
}

/// Decodes the escapes of a raw JSON string into `out`; returns the decoded length.
/// `\uXXXX` must encode ASCII (the architecture text is ASCII).
pub(crate) fn unescape(raw: &[u8], at: usize, out: &mut [u8]) -> Result<usize> {
    let err = |what| Error::InvalidWeights {
        what,
        name: Name::EMPTY,
        offset: at,
    };
    let (mut i, mut n) = (0, 0);
    while i < raw.len() {
        let mut c = raw[i];
        i += 1;
        if c == b'\\' {
            let e = raw.get(i).copied().unwrap_or(0);
            i += 1;
            c = match e {
                b'"' | b'\\' | b'/' => e,
                b'b' => 8,
                b'f' => 12,
                b'n' => b'\n',
                b'r' => b'\r',
                b't' => b'\t',
                b'u' => {
                    let hex = raw
                        .get(i..i + 4)
                        .ok_or_else(|| err("JSON: bad \\u escape"))?;
                    let mut v = 0u32;
                    for &h in hex {
                        let d = (h as char)
                            .to_digit(16)
                            .ok_or_else(|| err("JSON: bad \\u escape"))?;
                        v = v * 16 + d;
                    }
                    i += 4;
                    u8::try_from(v)
                        .ok()
                        .filter(u8::is_ascii)
                        .ok_or_else(|| err("metadata: non-ASCII \\u escape"))?
                }
                _ => return Err(err("JSON: bad escape")),
            };
        }
        let slot = out.get_mut(n).ok_or(Error::CapacityExceeded {
            what: "architecture metadata bytes",
            capacity: MAX_ARCH_JSON,
            requested: raw.len(),
        })?;
        *slot = c;
        n += 1;
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cursor_scalars() {
        let mut c = Cursor::new(b" 12 , 0 ,01", 0);
        assert_eq!(c.size().unwrap(), 12);
        c.expect(b',', "").unwrap();
        assert_eq!(c.size().unwrap(), 0);
        c.expect(b',', "").unwrap();
        assert!(c.size().is_err());
        let mut c = Cursor::new(b"1e-05 -2.5E+1 1.", 0);
        assert!((c.number().unwrap() - 1e-5).abs() < 1e-15);
        assert_eq!(c.number().unwrap(), -25.0);
        assert!(c.number().is_err());
        let mut c = Cursor::new(br#""a\"b\u0041" "x"#, 0);
        assert_eq!(c.string().unwrap(), br#"a\"b\u0041"#);
        assert!(c.string().is_err());
        let mut out = [0u8; 8];
        let n = unescape(br#"a\"b\u0041"#, 0, &mut out).unwrap();
        assert_eq!(&out[..n], b"a\"bA");
        assert!(unescape(br#"\u00e9"#, 0, &mut out).is_err());
        assert!(unescape(b"123456789", 0, &mut out).is_err());
    }

    #[test]
    fn cursor_values() {
        let text =
            br#" {"a": [1, -2.5e3, "x", true, false, null, [], {}], "b": {"c": [{"d": 0}]}} "#;
        let mut c = Cursor::new(text, 0);
        assert_eq!(c.value().unwrap(), &text[1..text.len() - 1]);
        c.end().unwrap();
        let mut c = Cursor::new(b"[1, 2] 3", 0);
        assert_eq!(c.value().unwrap(), b"[1, 2]");
        assert_eq!(c.value().unwrap(), b"3");
        let bad: [&[u8]; 9] = [
            b"[1,]",
            b"[1 2]",
            b"{\"a\" 1}",
            b"tru",
            b"nul",
            b"-",
            b"[",
            b"",
            b"{\"a\":}",
        ];
        for b in bad {
            assert!(
                Cursor::new(b, 0).value().is_err(),
                "{:?}",
                core::str::from_utf8(b)
            );
        }
        // MAX_DEPTH + 1 nested arrays are refused, MAX_DEPTH accepted.
        let mut deep = [b'['; 2 * MAX_DEPTH + 2];
        deep[MAX_DEPTH + 1..].fill(b']');
        assert!(Cursor::new(&deep, 0).value().is_err());
        let ok = &deep[1..2 * MAX_DEPTH + 1];
        assert_eq!(Cursor::new(ok, 0).value().unwrap(), ok);
    }
}
