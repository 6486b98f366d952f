//! 64-bit FNV-1a: the one hash of identities (a sweep's, a machine's
//! tag in temporary file names, an FMU's GUID). For telling things
//! apart, not for security.

/// FNV-1a's 64-bit offset basis: the hash of nothing.
pub const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// The hash of `bytes` continued from `seed` ([`OFFSET`] to start).
pub fn fnv1a(seed: u64, bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(seed, |h, b| (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3))
}

#[cfg(test)]
mod tests {
    /// The published test vectors of FNV-1a 64.
    #[test]
    fn known_values() {
        assert_eq!(super::fnv1a(super::OFFSET, b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(super::fnv1a(super::OFFSET, b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(super::fnv1a(super::OFFSET, b"foobar"), 0x8594_4171_f739_67e8);
    }
}
