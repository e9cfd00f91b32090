//! Bit-level I/O, most significant bit first, over caller-provided byte slices.
//!
//! The writer never writes past its slice: once full it keeps counting the bits it was asked
//! for, so the encoder learns how long a row would have been and can fall back to storing it
//! raw. The reader never reads past its slice: beyond the end it returns zero bits and the
//! caller sees the overrun in [`BitReader::bits_consumed`].

/// Longest field [`BitSink::put_bits`] takes: with fewer than 8 bits pending between calls, the
/// 64-bit accumulator then never overflows.
pub(crate) const MAX_PUT_BITS: u32 = 56;

/// Where the encoder's bits go: a byte slice, or nowhere when the decoder only replays the
/// encoder's model updates over a row that was stored raw.
pub(crate) trait BitSink {
    /// Appends the low `count` bits of `value`, `count` ≤ [`MAX_PUT_BITS`], `value` < 2^`count`.
    fn put_bits(&mut self, value: u64, count: u32);

    /// Appends `count` zero bits.
    #[inline(always)]
    fn put_zeros(&mut self, mut count: u32) {
        while count > MAX_PUT_BITS {
            self.put_bits(0, MAX_PUT_BITS);
            count -= MAX_PUT_BITS;
        }
        self.put_bits(0, count);
    }

    /// Appends a code from [`golomb_code`]: `len` bits, of which all but the low 32 are zero
    /// when `len` passes [`MAX_PUT_BITS`].
    #[inline(always)]
    fn put_code(&mut self, value: u64, len: u32) {
        if len <= MAX_PUT_BITS {
            self.put_bits(value, len);
        } else {
            // Rare: a long unary part (the value is below 2^32, see `golomb_code`).
            self.put_zeros(len - 32);
            self.put_bits(value & 0xffff_ffff, 32);
        }
    }

    /// Appends `mapped` as a limited-length Golomb–Rice code (see [`golomb_code`]).
    #[inline(always)]
    fn put_golomb(&mut self, mapped: u32, k: u32, limit: u32, qbpp: u32) {
        let (value, len) = golomb_code(mapped, k, limit, qbpp);
        self.put_code(value, len);
    }
}

/// `mapped` as a limited-length Golomb–Rice code of parameter `k` (T.87 A.5.3), as a value and
/// a length in bits: `mapped >> k` in unary (zeros closed by a one) and the `k` low bits, or,
/// when the unary part would reach `limit − qbpp − 1`, that many zeros, a one and `mapped − 1`
/// in `qbpp` bits. No code is longer than `limit` bits, and the value is below 2^(max(k, qbpp) +
/// 1), so below 2^32 for `k` ≤ 30 and `qbpp` ≤ 16: the rest of the length is leading zeros.
#[inline(always)]
pub(crate) fn golomb_code(mapped: u32, k: u32, limit: u32, qbpp: u32) -> (u64, u32) {
    let escape = limit - qbpp - 1;
    let high = mapped >> k;
    if high < escape {
        let value = (1u64 << k) | u64::from(mapped & ((1 << k) - 1));
        (value, high + k + 1)
    } else {
        let value = (1u64 << qbpp) | u64::from(mapped.wrapping_sub(1) & ((1 << qbpp) - 1));
        (value, limit)
    }
}

/// Discards bits (the decoder's replay of a raw row).
pub(crate) struct NullSink;

impl BitSink for NullSink {
    #[inline(always)]
    fn put_bits(&mut self, _value: u64, _count: u32) {}
}

/// Writes bits into a byte slice; counts, but drops, what does not fit.
///
/// After every field the whole 64-bit accumulator is stored at the current byte and the byte
/// position advances over the completed bytes: one unaligned store and no data-dependent branch
/// per code. So the bytes after the last completed one may be overwritten with zeros, up to
/// seven past the final length but never past the end of the slice.
pub(crate) struct BitWriter<'a> {
    out: &'a mut [u8],
    /// Completed bytes, including those dropped past the end of `out`.
    pos: usize,
    /// Pending bits, left-aligned: the oldest is bit 63, the ones below the pending ones zero.
    acc: u64,
    /// Pending bits, fewer than 8 between calls.
    pending: u32,
}

impl<'a> BitWriter<'a> {
    pub(crate) fn new(out: &'a mut [u8]) -> Self {
        Self {
            out,
            pos: 0,
            acc: 0,
            pending: 0,
        }
    }

    /// Bits asked for so far, written or not (`pos` counts dropped bytes too).
    pub(crate) fn total_bits(&self) -> usize {
        self.pos * 8 + self.pending as usize
    }

    /// Length in bytes once padded to a byte boundary.
    pub(crate) fn padded_len(&self) -> usize {
        self.total_bits().div_ceil(8)
    }

    /// Whether every byte so far fitted.
    pub(crate) fn fitted(&self) -> bool {
        self.padded_len() <= self.out.len()
    }

    /// Pads with zeros to a byte boundary, flushes, and returns the padded length.
    pub(crate) fn finish(mut self) -> usize {
        if self.pending > 0 {
            if let Some(slot) = self.out.get_mut(self.pos) {
                *slot = (self.acc >> 56) as u8;
            }
            self.pos += 1;
            self.pending = 0;
        }
        self.pos
    }

    /// Stores the completed bytes and drops them from the accumulator.
    #[inline(always)]
    fn flush(&mut self) {
        let bytes = self.pending >> 3;
        match self.out.get_mut(self.pos..self.pos + 8) {
            Some(slot) => slot.copy_from_slice(&self.acc.to_be_bytes()),
            None => store_at_end(self.out, self.pos, self.acc, bytes),
        }
        self.pos += bytes as usize;
        // bytes ≤ 7, so the shift is below 64.
        self.acc <<= bytes * 8;
        self.pending &= 7;
    }
}

/// Stores the first `bytes` bytes of `acc` at `pos` near the end of `out`, one at a time,
/// dropping what does not fit. Out of line and by value, so that the writer itself can stay in
/// registers.
#[cold]
#[inline(never)]
fn store_at_end(out: &mut [u8], pos: usize, acc: u64, bytes: u32) {
    for (i, byte) in acc.to_be_bytes().into_iter().enumerate() {
        if i < bytes as usize
            && let Some(slot) = out.get_mut(pos + i)
        {
            *slot = byte;
        }
    }
}

impl BitSink for BitWriter<'_> {
    #[inline(always)]
    fn put_bits(&mut self, value: u64, count: u32) {
        // pending < 8 and count ≤ 56: the field fits below the pending bits. A zero count has
        // a zero value, so the wrapped shift of `wrapping_shl` is harmless.
        self.acc |= value.wrapping_shl(64u32.wrapping_sub(count)) >> self.pending;
        self.pending += count;
        self.flush();
    }
}

/// Reads bits from a byte slice; zeros beyond its end.
pub(crate) struct BitReader<'a> {
    input: &'a [u8],
    /// Bytes loaded into `acc` (may pass the end of `input`).
    pos: usize,
    /// Unread bits, left-aligned: the next bit is bit 63.
    acc: u64,
    available: u32,
}

impl<'a> BitReader<'a> {
    pub(crate) fn new(input: &'a [u8]) -> Self {
        Self {
            input,
            pos: 0,
            acc: 0,
            available: 0,
        }
    }

    /// Bits read so far, counting zeros read past the end of the input.
    pub(crate) fn bits_consumed(&self) -> usize {
        self.pos * 8 - self.available as usize
    }

    /// Tops the accumulator up to at least 56 bits (called with fewer than 57).
    #[inline(always)]
    fn refill(&mut self) {
        if let Some(chunk) = self.input.get(self.pos..self.pos + 8) {
            let mut word = [0u8; 8];
            word.copy_from_slice(chunk);
            // The bits of a partly loaded byte are or-ed in again at the same place next
            // time, which leaves them unchanged.
            self.acc |= u64::from_be_bytes(word) >> self.available;
            let bytes = (63 - self.available) >> 3;
            self.pos += bytes as usize;
            self.available += bytes * 8;
        } else {
            while self.available <= 56 {
                let byte = self.input.get(self.pos).copied().unwrap_or(0);
                self.acc |= u64::from(byte) << (56 - self.available);
                self.available += 8;
                self.pos += 1;
            }
        }
    }

    /// Reads `count` ≤ 32 bits.
    #[inline(always)]
    pub(crate) fn get_bits(&mut self, count: u32) -> u32 {
        if count == 0 {
            return 0;
        }
        if self.available < count {
            self.refill();
        }
        let value = (self.acc >> (64 - count)) as u32;
        self.acc <<= count;
        self.available -= count;
        value
    }

    /// Reads a limited-length Golomb–Rice code (see [`BitSink::put_golomb`]); `None` when the
    /// unary part is longer than any encoder writes.
    #[inline(always)]
    pub(crate) fn get_golomb(&mut self, k: u32, limit: u32, qbpp: u32) -> Option<u32> {
        let escape = limit - qbpp - 1;
        if self.available < 57 {
            self.refill();
        }
        // escape ≤ 47 < 56, so the closing one of any valid code is in the accumulator.
        let zeros = self.acc.leading_zeros();
        if zeros > escape {
            return None;
        }
        self.acc <<= zeros + 1;
        self.available -= zeros + 1;
        if zeros < escape {
            Some((zeros << k) | self.get_bits(k))
        } else {
            Some(self.get_bits(qbpp) + 1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bits_round_trip_through_writer_and_reader() {
        let mut buf = [0u8; 64];
        let mut w = BitWriter::new(&mut buf);
        let items: [(u32, u32); 7] = [
            (1, 1),
            (0x5a, 7),
            (0xffff, 16),
            (0, 3),
            (0x12345, 20),
            (0xdead_beef, 32),
            (3, 2),
        ];
        for (v, n) in items {
            w.put_bits(u64::from(v) & ((1u64 << n) - 1), n);
        }
        w.put_golomb(77, 2, 32, 8);
        w.put_golomb(200, 0, 32, 8); // escaped
        let len = w.finish();
        assert_eq!(len, (81usize + 22 + 32).div_ceil(8));
        let mut r = BitReader::new(&buf[..len]);
        for (v, n) in items {
            assert_eq!(r.get_bits(n), v & ((1u64 << n) - 1) as u32);
        }
        assert_eq!(r.get_golomb(2, 32, 8), Some(77));
        assert_eq!(r.get_golomb(0, 32, 8), Some(200));
        assert!(r.bits_consumed() <= len * 8);
    }

    #[test]
    fn writer_counts_what_does_not_fit() {
        let mut buf = [0u8; 3];
        let mut w = BitWriter::new(&mut buf);
        w.put_bits(0xabcd_ef01, 32);
        w.put_bits(0x3, 2);
        assert!(!w.fitted());
        assert_eq!(w.total_bits(), 34);
        assert_eq!(w.finish(), 5);
        assert_eq!(buf, [0xab, 0xcd, 0xef]);
    }
}
