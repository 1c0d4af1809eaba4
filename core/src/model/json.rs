//! A strict, allocation-free reader of the safetensors header: 8 bytes little-endian
//! header length, then a JSON object (RFC 8259 syntax, checked) mapping tensor names to
//! `{"dtype", "shape", "data_offsets"}`, plus an optional `__metadata__` object of
//! strings. core has no allocator, so instead of building a document the reader walks the
//! header twice: once for the metadata, once handing each tensor entry to the caller.

use super::Name;
use super::arch::{MAX_RANK, Shape};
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

/// One tensor entry of the header.
pub(crate) struct Entry<'a> {
    /// Raw name (no escapes allowed).
    pub name: &'a [u8],
    /// File offset of the name, for errors.
    pub at: usize,
    /// Raw dtype string.
    pub dtype: &'a [u8],
    /// Shape.
    pub shape: Shape,
    /// Byte range within the data section.
    pub begin: usize,
    /// End of the byte range (exclusive).
    pub end: usize,
}

/// What the header says besides the tensors.
#[derive(Default)]
pub(crate) struct Meta<'a> {
    /// The raw (escaped) `architecture` string and its file offset.
    pub architecture: Option<(&'a [u8], usize)>,
}

/// The split file: header JSON and data section.
pub(crate) struct Header<'a> {
    json: &'a [u8],
    /// The data section after the header.
    pub data: &'a [u8],
    /// The metadata.
    pub meta: Meta<'a>,
}

impl<'a> Header<'a> {
    /// Splits `bytes` and checks the header (syntax, metadata, entry forms).
    pub(crate) fn parse(bytes: &'a [u8]) -> Result<Self> {
        let err = |what, offset| Error::InvalidWeights {
            what,
            name: Name::EMPTY,
            offset,
        };
        let len_bytes = bytes
            .get(..8)
            .ok_or(err("truncated: no 8-byte header length", 0))?;
        let mut lb = [0u8; 8];
        lb.copy_from_slice(len_bytes);
        let n = u64::from_le_bytes(lb);
        let avail = (bytes.len() - 8) as u64;
        if n > avail {
            return Err(err("truncated: header length exceeds the file", 0));
        }
        let n = n as usize;
        let json = &bytes[8..8 + n];
        let mut h = Header {
            json,
            data: &bytes[8 + n..],
            meta: Meta::default(),
        };
        let mut meta = Meta::default();
        h.walk(&mut meta, &mut |_| Ok(()))?;
        h.meta = meta;
        Ok(h)
    }

    /// Hands every tensor entry to `f`, in file order.
    pub(crate) fn entries(&self, f: &mut dyn FnMut(Entry<'a>) -> Result<()>) -> Result<()> {
        let mut meta = Meta::default();
        self.walk(&mut meta, f)
    }

    fn walk(&self, meta: &mut Meta<'a>, f: &mut dyn FnMut(Entry<'a>) -> Result<()>) -> Result<()> {
        let mut c = Cursor::new(self.json, 8);
        let mut seen_meta = false;
        c.object(|c, key, at| {
            if key == b"__metadata__" {
                if seen_meta {
                    return Err(Error::InvalidWeights {
                        what: "duplicate __metadata__",
                        name: Name::EMPTY,
                        offset: at,
                    });
                }
                seen_meta = true;
                return metadata(c, meta);
            }
            if key.contains(&b'\\') {
                return Err(Error::InvalidWeights {
                    what: "escaped tensor names are not supported",
                    name: Name::from_bytes(key),
                    offset: at,
                });
            }
            let e = entry(c, key, at)?;
            f(e)
        })?;
        c.end()
    }
}

fn metadata<'a>(c: &mut Cursor<'a>, meta: &mut Meta<'a>) -> Result<()> {
    let (mut format, mut version) = (false, false);
    c.object(|c, key, at| {
        let value_at = c.offset();
        let value = c.string()?;
        let bad = |what| Error::InvalidWeights {
            what,
            name: Name::from_bytes(key),
            offset: at,
        };
        match key {
            b"architecture" => {
                if meta.architecture.is_some() {
                    return Err(bad("metadata: duplicate key"));
                }
                meta.architecture = Some((value, value_at + 1));
            }
            b"format" => {
                if format {
                    return Err(bad("metadata: duplicate key"));
                }
                format = true;
                if value != b"sutureformer" {
                    return Err(bad("metadata: format is not \"sutureformer\""));
                }
            }
            b"format_version" => {
                if version {
                    return Err(bad("metadata: duplicate key"));
                }
                version = true;
                if value != b"1" {
                    return Err(bad("metadata: unsupported format_version (expected \"1\")"));
                }
            }
            _ => {}
        }
        Ok(())
    })
}

fn entry<'a>(c: &mut Cursor<'a>, name: &'a [u8], at: usize) -> Result<Entry<'a>> {
    let mut dtype = None;
    let mut shape = None;
    let mut offsets = None;
    let bad = |what| Error::InvalidWeights {
        what,
        name: Name::from_bytes(name),
        offset: at,
    };
    c.object(|c, key, _| {
        match key {
            b"dtype" if dtype.is_none() => dtype = Some(c.string()?),
            b"shape" if shape.is_none() => {
                let mut dims = [0usize; MAX_RANK];
                let n = c.size_array(&mut dims)?;
                shape = Some(Shape::new(&dims[..n])?);
            }
            b"data_offsets" if offsets.is_none() => {
                let mut o = [0usize; 2];
                if c.size_array(&mut o)? != 2 {
                    return Err(bad("data_offsets must hold two numbers"));
                }
                offsets = Some((o[0], o[1]));
            }
            b"dtype" | b"shape" | b"data_offsets" => {
                return Err(bad("duplicate key in a tensor entry"));
            }
            _ => return Err(bad("unknown key in a tensor entry")),
        }
        Ok(())
    })?;
    let (Some(dtype), Some(shape), Some((begin, end))) = (dtype, shape, offsets) else {
        return Err(bad("tensor entry lacks dtype, shape or data_offsets"));
    };
    Ok(Entry {
        name,
        at,
        dtype,
        shape,
        begin,
        end,
    })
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
        let text = br#" {"a": [1, -2.5e3, "x", true, false, null, [], {}], "b": {"c": [{"d": 0}]}} "#;
        let mut c = Cursor::new(text, 0);
        assert_eq!(c.value().unwrap(), &text[1..text.len() - 1]);
        c.end().unwrap();
        let mut c = Cursor::new(b"[1, 2] 3", 0);
        assert_eq!(c.value().unwrap(), b"[1, 2]");
        assert_eq!(c.value().unwrap(), b"3");
        let bad: [&[u8]; 9] = [
            b"[1,]", b"[1 2]", b"{\"a\" 1}", b"tru", b"nul", b"-", b"[", b"", b"{\"a\":}",
        ];
        for b in bad {
            assert!(Cursor::new(b, 0).value().is_err(), "{:?}", core::str::from_utf8(b));
        }
        // MAX_DEPTH + 1 nested arrays are refused, MAX_DEPTH accepted.
        let mut deep = [b'['; 2 * MAX_DEPTH + 2];
        deep[MAX_DEPTH + 1..].fill(b']');
        assert!(Cursor::new(&deep, 0).value().is_err());
        let ok = &deep[1..2 * MAX_DEPTH + 1];
        assert_eq!(Cursor::new(ok, 0).value().unwrap(), ok);
    }

    #[test]
    fn header_walk() {
        let mut file = [0u8; 256];
        let json = br#"{"__metadata__":{"format":"sutureformer","x":"y"},"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}}"#;
        file[..8].copy_from_slice(&(json.len() as u64).to_le_bytes());
        file[8..8 + json.len()].copy_from_slice(json);
        let bytes = &file[..8 + json.len() + 8];
        let h = Header::parse(bytes).unwrap();
        assert!(h.meta.architecture.is_none());
        assert_eq!(h.data.len(), 8);
        let mut n = 0;
        h.entries(&mut |e| {
            assert_eq!(e.name, b"a");
            assert_eq!(e.shape.as_slice(), &[2]);
            assert_eq!((e.begin, e.end), (0, 8));
            n += 1;
            Ok(())
        })
        .unwrap();
        assert_eq!(n, 1);
        assert!(Header::parse(&bytes[..7]).is_err());
        assert!(Header::parse(&bytes[..8 + json.len() - 1]).is_err());
        let bad: [&[u8]; 5] = [
            br#"{"a":{"dtype":"F32","shape":[2]}}"#,
            br#"{"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8],"x":1}}"#,
            br#"{"__metadata__":{"format":"other"}}"#,
            br#"{"a":{"dtype":"F32","shape":[1,1,1,1,1],"data_offsets":[0,4]}}"#,
            br#"{} x"#,
        ];
        for j in bad {
            let mut file = [0u8; 256];
            file[..8].copy_from_slice(&(j.len() as u64).to_le_bytes());
            file[8..8 + j.len()].copy_from_slice(j);
            assert!(Header::parse(&file[..8 + j.len()]).is_err());
        }
    }
}
