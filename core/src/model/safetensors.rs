//! A strict, allocation-free reader of the safetensors header: 8 bytes little-endian
//! header length, then a JSON object mapping tensor names to
//! `{"dtype", "shape", "data_offsets"}`, plus an optional `__metadata__` object of
//! strings. core has no allocator, so instead of building a document the reader walks the
//! header twice: once for the metadata, once handing each tensor entry to the caller.

use super::arch::{MAX_RANK, Shape};
use super::json::Cursor;
use crate::name::Name;
use crate::{Error, Result};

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
    /// The raw `guidance_mode` string (`window` | `causal`) and its file offset.
    pub guidance_mode: Option<(&'a [u8], usize)>,
    /// The raw `obs_stride` string (a positive integer) and its file offset.
    pub obs_stride: Option<(&'a [u8], usize)>,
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
            b"guidance_mode" | b"obs_stride" => {
                let field = if key == b"guidance_mode" {
                    &mut meta.guidance_mode
                } else {
                    &mut meta.obs_stride
                };
                if field.is_some() {
                    return Err(bad("metadata: duplicate key"));
                }
                *field = Some((value, value_at + 1));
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
