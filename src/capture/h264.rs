//! The bits of H.264 the MP4 replay needs outside the decoder: the sequence
//! parameter set header (to refuse what OpenH264 cannot decode with a clear
//! message, and to learn the luma range), and the conversion of MP4's
//! length-prefixed NAL units to the Annex-B start-code stream OpenH264 reads.
//!
//! Invariants: parsing never panics on malformed input (every read is
//! bounds-checked and reports what was cut short).

/// The widest or tallest video decoded (4K; the same bound as still images).
pub const MAX_VIDEO_SIDE: u32 = crate::capture::still::MAX_IMAGE_SIDE;

/// What we need to know from a sequence parameter set (ITU-T H.264 7.3.2.1.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpsInfo {
    pub profile_idc: u8,
    pub level_idc: u8,
    /// 0 monochrome, 1 4:2:0, 2 4:2:2, 3 4:4:4.
    pub chroma_format_idc: u32,
    pub bit_depth_luma: u32,
    /// False for interlaced (field or MBAFF) coding.
    pub frame_mbs_only: bool,
    /// Display size after cropping.
    pub width: u32,
    pub height: u32,
    /// VUI `video_full_range_flag` (0-255 luma) rather than 16-235.
    pub full_range: bool,
}

impl SpsInfo {
    /// The profile's name, for messages.
    pub fn profile_name(&self) -> &'static str {
        match self.profile_idc {
            66 => "Baseline",
            77 => "Main",
            88 => "Extended",
            100 => "High",
            110 => "High 10",
            122 => "High 4:2:2",
            244 => "High 4:4:4",
            _ => "unknown",
        }
    }

    /// Why OpenH264 cannot decode this stream, if it cannot: it decodes
    /// 8-bit 4:2:0 progressive video only.
    pub fn unsupported_reason(&self) -> Option<String> {
        if self.chroma_format_idc != 1 {
            Some(format!(
                "chroma format {} (only 4:2:0 is supported)",
                match self.chroma_format_idc {
                    0 => "monochrome",
                    2 => "4:2:2",
                    _ => "4:4:4",
                }
            ))
        } else if self.bit_depth_luma != 8 {
            Some(format!(
                "{}-bit video (only 8-bit is supported)",
                self.bit_depth_luma
            ))
        } else if !self.frame_mbs_only {
            Some("interlaced video (only progressive is supported)".to_owned())
        } else if self.width > MAX_VIDEO_SIDE || self.height > MAX_VIDEO_SIDE {
            // Refused before the decoder allocates its frame buffers.
            Some(format!(
                "frames of {}x{} (at most {MAX_VIDEO_SIDE}x{MAX_VIDEO_SIDE})",
                self.width, self.height
            ))
        } else {
            None
        }
    }
}

/// Exp-Golomb bit reader over an RBSP (emulation prevention removed).
struct Bits {
    data: Vec<u8>,
    pos: usize,
}

impl Bits {
    fn new(nal_payload: &[u8]) -> Self {
        // Remove emulation prevention bytes: 00 00 03 -> 00 00.
        let mut data = Vec::with_capacity(nal_payload.len());
        let mut zeros = 0;
        for &b in nal_payload {
            if zeros >= 2 && b == 3 {
                zeros = 0;
                continue;
            }
            zeros = if b == 0 { zeros + 1 } else { 0 };
            data.push(b);
        }
        Bits { data, pos: 0 }
    }

    fn bit(&mut self) -> Result<u32, String> {
        let byte = self
            .data
            .get(self.pos / 8)
            .ok_or("the sequence parameter set is cut short")?;
        let b = (byte >> (7 - self.pos % 8)) & 1;
        self.pos += 1;
        Ok(u32::from(b))
    }

    fn bits(&mut self, n: u32) -> Result<u32, String> {
        let mut v = 0;
        for _ in 0..n {
            v = (v << 1) | self.bit()?;
        }
        Ok(v)
    }

    fn flag(&mut self) -> Result<bool, String> {
        Ok(self.bit()? == 1)
    }

    fn ue(&mut self) -> Result<u32, String> {
        let mut zeros = 0;
        while self.bit()? == 0 {
            zeros += 1;
            if zeros > 31 {
                return Err("malformed exp-golomb code in the sequence parameter set".into());
            }
        }
        Ok(((1u64 << zeros) - 1 + u64::from(self.bits(zeros)?)) as u32)
    }

    fn se(&mut self) -> Result<i32, String> {
        let k = self.ue()?;
        let magnitude = k.div_ceil(2) as i32;
        Ok(if k % 2 == 1 { magnitude } else { -magnitude })
    }
}

/// Profiles whose SPS carries chroma format, bit depth and scaling lists.
const HIGH_PROFILES: &[u8] = &[100, 110, 122, 244, 44, 83, 86, 118, 128, 138, 139, 134, 135];

/// Parse a sequence parameter set NAL unit (with its one-byte NAL header).
pub fn parse_sps(nal: &[u8]) -> Result<SpsInfo, String> {
    let header = *nal.first().ok_or("empty sequence parameter set")?;
    if header & 0x1F != 7 {
        return Err(format!(
            "NAL type {} is not a sequence parameter set",
            header & 0x1F
        ));
    }
    let mut r = Bits::new(&nal[1..]);
    let profile_idc = r.bits(8)? as u8;
    let _constraints = r.bits(8)?;
    let level_idc = r.bits(8)? as u8;
    let _sps_id = r.ue()?;
    let (mut chroma_format_idc, mut bit_depth_luma) = (1, 8);
    if HIGH_PROFILES.contains(&profile_idc) {
        chroma_format_idc = r.ue()?;
        if chroma_format_idc == 3 {
            let _separate_colour_plane = r.flag()?;
        }
        bit_depth_luma = r.ue()?.saturating_add(8);
        let _bit_depth_chroma = r.ue()?;
        let _qpprime_bypass = r.flag()?;
        if r.flag()? {
            let lists = if chroma_format_idc == 3 { 12 } else { 8 };
            for i in 0..lists {
                if r.flag()? {
                    skip_scaling_list(&mut r, if i < 6 { 16 } else { 64 })?;
                }
            }
        }
    }
    let _log2_max_frame_num = r.ue()?;
    match r.ue()? {
        0 => {
            let _log2_max_poc_lsb = r.ue()?;
        }
        1 => {
            let _delta_pic_order_always_zero = r.flag()?;
            let _offset_for_non_ref_pic = r.se()?;
            let _offset_for_top_to_bottom = r.se()?;
            let cycle = r.ue()?;
            if cycle > 255 {
                return Err(format!("pic order count cycle of {cycle} frames"));
            }
            for _ in 0..cycle {
                let _offset = r.se()?;
            }
        }
        _ => {}
    }
    let _max_num_ref_frames = r.ue()?;
    let _gaps_allowed = r.flag()?;
    let width_mbs = r.ue()?.saturating_add(1);
    let height_map_units = r.ue()?.saturating_add(1);
    let frame_mbs_only = r.flag()?;
    if !frame_mbs_only {
        let _mbaff = r.flag()?;
    }
    let _direct_8x8 = r.flag()?;
    let frame_height_factor = if frame_mbs_only { 1 } else { 2 };
    let mut width = width_mbs.saturating_mul(16);
    let mut height = height_map_units.saturating_mul(16 * frame_height_factor);
    if r.flag()? {
        let (left, right, top, bottom) = (r.ue()?, r.ue()?, r.ue()?, r.ue()?);
        let (sub_w, sub_h) = match chroma_format_idc {
            0 => (1, 1),
            1 => (2, 2),
            2 => (2, 1),
            _ => (1, 1),
        };
        let crop_x = left.saturating_add(right).saturating_mul(sub_w);
        let crop_y = top
            .saturating_add(bottom)
            .saturating_mul(sub_h * frame_height_factor);
        width = width.saturating_sub(crop_x);
        height = height.saturating_sub(crop_y);
    }
    let mut full_range = false;
    // VUI: a stream that stops before it is fine (all defaults).
    if r.flag().unwrap_or(false) {
        full_range = vui_full_range(&mut r).unwrap_or(false);
    }
    if width == 0 || height == 0 {
        return Err(format!(
            "sequence parameter set gives a frame of {width}x{height}"
        ));
    }
    Ok(SpsInfo {
        profile_idc,
        level_idc,
        chroma_format_idc,
        bit_depth_luma,
        frame_mbs_only,
        width,
        height,
        full_range,
    })
}

fn skip_scaling_list(r: &mut Bits, size: usize) -> Result<(), String> {
    let (mut last, mut next) = (8i32, 8i32);
    for _ in 0..size {
        if next != 0 {
            let delta = r.se()?;
            // delta is outside bytes (up to +-2^31): no i32 overflow.
            next = (i64::from(last) + i64::from(delta)).rem_euclid(256) as i32;
        }
        if next != 0 {
            last = next;
        }
    }
    Ok(())
}

fn vui_full_range(r: &mut Bits) -> Result<bool, String> {
    if r.flag()? {
        // aspect_ratio_info: idc, and an explicit SAR for idc 255 (Extended_SAR).
        if r.bits(8)? == 255 {
            r.bits(16)?;
            r.bits(16)?;
        }
    }
    if r.flag()? {
        let _overscan_appropriate = r.flag()?;
    }
    if r.flag()? {
        let _video_format = r.bits(3)?;
        return r.flag();
    }
    Ok(false)
}

/// Append `sample` (NAL units each prefixed by a big-endian length of
/// `length_size` bytes, as MP4 stores them) to `out` as Annex-B.
pub fn avcc_to_annexb(sample: &[u8], length_size: usize, out: &mut Vec<u8>) -> Result<(), String> {
    if !(1..=4).contains(&length_size) {
        return Err(format!("NAL length size of {length_size} bytes"));
    }
    let mut p = 0;
    while p < sample.len() {
        let Some(len_bytes) = sample.get(p..p.saturating_add(length_size)) else {
            return Err(format!("a NAL length is cut short at byte {p}"));
        };
        let len = len_bytes
            .iter()
            .fold(0usize, |acc, &b| (acc << 8) | usize::from(b));
        p += length_size;
        let Some(nal) = p.checked_add(len).and_then(|end| sample.get(p..end)) else {
            return Err(format!(
                "a NAL unit of {len} bytes at byte {p} runs past the sample end ({})",
                sample.len()
            ));
        };
        out.extend_from_slice(&[0, 0, 0, 1]);
        out.extend_from_slice(nal);
        p += len;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SPS of an x264 640x360 High profile stream (from its `avcC` box).
    const HIGH_640X360: &[u8] = &[
        0x67, 0x64, 0x00, 0x16, 0xac, 0xd9, 0x40, 0xa0, 0x2f, 0xf9, 0x70, 0x16, 0xa0, 0x40, 0x40,
        0xb4, 0xa0, 0x00, 0x00, 0x03, 0x00, 0x20, 0x00, 0x00, 0x03, 0x02, 0x81, 0xe2, 0xc5, 0xb2,
        0xc0,
    ];
    /// SPS of an x264 320x240 High profile stream encoded from `yuvj420p`.
    const HIGH_320X240_FULL_RANGE: &[u8] = &[
        0x67, 0x64, 0x00, 0x0c, 0xac, 0xd9, 0x41, 0x41, 0xfb, 0x01, 0x6c, 0x80, 0x00, 0x00, 0x03,
        0x00, 0x80, 0x00, 0x00, 0x05, 0x07, 0x8a, 0x14, 0xcb,
    ];

    #[test]
    fn parses_an_x264_high_profile_sps() {
        let sps = parse_sps(HIGH_640X360).unwrap();
        assert_eq!(sps.profile_name(), "High");
        assert_eq!((sps.width, sps.height), (640, 360));
        assert_eq!(sps.chroma_format_idc, 1);
        assert_eq!(sps.bit_depth_luma, 8);
        assert!(sps.frame_mbs_only);
        assert!(!sps.full_range);
        assert_eq!(sps.unsupported_reason(), None);
    }

    #[test]
    fn reads_the_full_range_flag() {
        let sps = parse_sps(HIGH_320X240_FULL_RANGE).unwrap();
        assert_eq!((sps.width, sps.height), (320, 240));
        assert!(sps.full_range);
    }

    #[test]
    fn malformed_sps_is_an_error_not_a_panic() {
        assert!(parse_sps(&[]).is_err());
        assert!(parse_sps(&[0x68, 1, 2]).is_err());
        for cut in 1..HIGH_640X360.len() - 6 {
            // Cut short before the VUI: must fail or succeed, never panic.
            let _ = parse_sps(&HIGH_640X360[..cut]);
        }
        assert!(parse_sps(&[0x67, 0x64, 0, 0x1e, 0, 0, 0, 0, 0, 0]).is_err());
    }

    #[test]
    fn annexb_conversion() {
        let mut out = Vec::new();
        avcc_to_annexb(&[0, 0, 0, 2, 0x65, 0xAA, 0, 0, 0, 1, 0x41], 4, &mut out).unwrap();
        assert_eq!(out, [0, 0, 0, 1, 0x65, 0xAA, 0, 0, 0, 1, 0x41]);
        out.clear();
        avcc_to_annexb(&[0, 2, 0x65, 0xAA], 2, &mut out).unwrap();
        assert_eq!(out, [0, 0, 0, 1, 0x65, 0xAA]);
        let err = avcc_to_annexb(&[0, 0, 0, 9, 0x65], 4, &mut out).unwrap_err();
        assert!(err.contains("runs past"), "{err}");
        assert!(avcc_to_annexb(&[0, 0], 4, &mut out).is_err());
    }

    fn sps_seeds() -> Vec<Vec<u8>> {
        vec![HIGH_640X360.to_vec(), HIGH_320X240_FULL_RANGE.to_vec()]
    }

    #[test]
    fn an_sps_claiming_a_huge_frame_is_unsupported() {
        let mut sps = parse_sps(HIGH_640X360).unwrap();
        assert_eq!(sps.unsupported_reason(), None);
        sps.width = 16384;
        assert!(sps.unsupported_reason().unwrap().contains("16384"));
    }

    proptest::proptest! {
        #![proptest_config(crate::fuzz::config())]
        #[test]
        fn fuzz_sps_never_panics(bytes in crate::fuzz::outside_bytes(sps_seeds())) {
            if let Ok(sps) = parse_sps(&bytes) {
                let _ = sps.unsupported_reason();
            }
        }

        #[test]
        fn fuzz_access_units_never_panic(
            bytes in crate::fuzz::outside_bytes(vec![
                [&[0, 0, 0, 31][..], HIGH_640X360, &[0, 0, 0, 4, 0x68, 0xeb, 0xe3, 0xcb]].concat(),
                [&[0, 31][..], HIGH_320X240_FULL_RANGE].concat(),
            ]),
            length_size in 0usize..6,
        ) {
            let mut out = Vec::new();
            if avcc_to_annexb(&bytes, length_size, &mut out).is_ok() {
                // Each NAL gains a 4-byte start code and loses its length prefix.
                proptest::prop_assert!(out.len() <= bytes.len() * 4 + 4);
            }
        }
    }
}
