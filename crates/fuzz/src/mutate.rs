//! The mutator: stacked ("havoc") edits of a seed, biased towards its header, where the sizes and offsets
//! that a reader must not trust live.

/// A reproducible xorshift64 source.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    /// A source from `seed` (0 is replaced by a fixed non-zero value).
    pub fn new(seed: u64) -> Self {
        Self(if seed == 0 {
            0x9e37_79b9_7f4a_7c15
        } else {
            seed
        })
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    /// Uniform in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }
}

/// Values a header field should never be trusted with, as text.
const EVIL_TEXT: &[&str] = &[
    "0",
    "-1",
    "-7",
    "1",
    "2",
    "3",
    "4294967296",
    "4294967295",
    "2147483648",
    "18446744073709551615",
    "99999999999",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "1e-308",
    "",
    "x",
    " ",
    "65536 65536 65536",
    "0 0 0",
    "%d",
    "LIST",
    "LOCAL",
    "..",
    "/dev/zero",
    "\u{0}",
];

/// Extreme binary field values (little-endian 32 bits; shorter fields take the low bytes).
const EVIL_WORDS: &[u32] = &[
    0,
    1,
    0xffff_ffff,
    0x7fff_ffff,
    0x8000_0000,
    0xffff,
    0x8000,
    0x7fff,
    0x0001_0000,
    0xffff_fffe,
];

/// How a seed's bytes are laid out, for the mutator's choices.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// A text header (NRRD, MetaImage, JSON): numbers and lines are edited as text.
    Text,
    /// A binary header (DICOM, NIfTI, raw specs): fields are overwritten with extreme words.
    Binary,
}

/// Writes into `out` a mutation of `seed`: 1 to 8 stacked edits, most of them in the first `head` bytes.
pub fn mutate(seed: &[u8], head: usize, layout: Layout, rng: &mut Rng, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(seed);
    let most = if rng.below(4) == 0 { 8 } else { 3 };
    let edits = 1 + rng.below(most);
    for _ in 0..edits {
        let len = out.len();
        let head = head.min(len).max(1);
        // Positions: three in four in the header.
        let pos = |rng: &mut Rng, len: usize| {
            if rng.below(4) < 3 {
                rng.below(head.min(len))
            } else {
                rng.below(len)
            }
        };
        if len == 0 {
            out.push(rng.next_u64() as u8);
            continue;
        }
        match rng.below(11) {
            0 => {
                let p = pos(rng, len);
                out.truncate(p);
            }
            1 | 2 => {
                let p = pos(rng, len);
                out[p] ^= 1 << rng.below(8);
            }
            3 => {
                let p = pos(rng, len);
                out[p] = rng.next_u64() as u8;
            }
            4 => {
                // Delete a short run.
                let p = pos(rng, len);
                let n = (1 + rng.below(16)).min(len - p);
                out.drain(p..p + n);
            }
            5 => {
                // Duplicate a run (a repeated element or header line).
                let p = pos(rng, len);
                let n = (1 + rng.below(64)).min(len - p);
                let chunk: Vec<u8> = out[p..p + n].to_vec();
                let q = pos(rng, len);
                out.splice(q..q, chunk);
            }
            6 => {
                // Insert random bytes.
                let p = pos(rng, len);
                let n = 1 + rng.below(8);
                let bytes: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
                out.splice(p..p, bytes);
            }
            7 | 8 if layout == Layout::Text => replace_number(out, head, rng),
            9 if layout == Layout::Text => edit_line(out, head, rng),
            _ => {
                // A 1-, 2-, 4- or 8-byte field overwritten with an extreme value, at any alignment.
                let w = EVIL_WORDS[rng.below(EVIL_WORDS.len())];
                let width = [1usize, 2, 4, 8][rng.below(4)];
                let p = pos(rng, len);
                let bytes =
                    (w as u64 | if width == 8 { (w as u64) << 32 } else { 0 }).to_le_bytes();
                let end = (p + width).min(len);
                let n = end - p;
                let big_endian = rng.below(2) == 0;
                for (i, b) in out[p..end].iter_mut().enumerate() {
                    *b = if big_endian {
                        bytes[n - 1 - i]
                    } else {
                        bytes[i]
                    };
                }
            }
        }
    }
}

/// Replaces one run of digits (with sign, point and exponent) in the header by an evil value.
fn replace_number(d: &mut Vec<u8>, head: usize, rng: &mut Rng) {
    let head = head.min(d.len());
    let starts: Vec<usize> = (0..head)
        .filter(|&k| d[k].is_ascii_digit() && (k == 0 || !d[k - 1].is_ascii_digit()))
        .collect();
    let Some(&s) = starts.get(rng.below(starts.len())) else {
        return;
    };
    let mut e = s;
    while e < d.len() && (d[e].is_ascii_digit() || matches!(d[e], b'.' | b'e' | b'E' | b'-' | b'+'))
    {
        e += 1;
    }
    let v = EVIL_TEXT[rng.below(EVIL_TEXT.len())].as_bytes();
    d.splice(s..e, v.iter().copied());
}

/// Drops, duplicates or swaps a whole header line.
fn edit_line(d: &mut Vec<u8>, head: usize, rng: &mut Rng) {
    let head = head.min(d.len());
    let mut starts = vec![0usize];
    starts.extend((0..head).filter(|&k| d[k] == b'\n').map(|k| k + 1));
    starts.retain(|&s| s < head);
    if starts.is_empty() {
        return;
    }
    let i = rng.below(starts.len());
    let s = starts[i];
    let e = d[s..]
        .iter()
        .position(|&b| b == b'\n')
        .map_or(d.len(), |p| s + p + 1);
    match rng.below(3) {
        0 => {
            d.drain(s..e);
        }
        1 => {
            let line = d[s..e].to_vec();
            d.splice(s..s, line);
        }
        _ => {
            // Give the line's value an evil one: `key: value` / `Key = value`.
            let line = &d[s..e];
            if let Some(p) = line.iter().position(|&b| b == b':' || b == b'=') {
                let v = EVIL_TEXT[rng.below(EVIL_TEXT.len())].as_bytes();
                let end = if d[e - 1] == b'\n' { e - 1 } else { e };
                d.splice(s + p + 1..end, b" ".iter().chain(v).copied());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutations_are_reproducible_and_change_the_seed() {
        let seed = b"NRRD0004\ndimension: 3\nsizes: 8 8 8\ntype: short\n\n0123456789".to_vec();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        let (mut r1, mut r2) = (Rng::new(7), Rng::new(7));
        let mut changed = 0;
        for _ in 0..1000 {
            mutate(&seed, 48, Layout::Text, &mut r1, &mut a);
            mutate(&seed, 48, Layout::Text, &mut r2, &mut b);
            assert_eq!(a, b);
            changed += usize::from(a != seed);
        }
        assert!(
            changed > 900,
            "{changed} of 1000 mutations changed the seed"
        );
    }

    #[test]
    fn empty_and_tiny_seeds_do_not_panic() {
        let mut r = Rng::new(1);
        let mut out = Vec::new();
        for seed in [&b""[..], b"x", b"\n", b"1"] {
            for layout in [Layout::Text, Layout::Binary] {
                for _ in 0..1000 {
                    mutate(seed, 16, layout, &mut r, &mut out);
                }
            }
        }
    }
}
