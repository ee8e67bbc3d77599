//! riskplan's own map format, `.rpm`: compact, versioned, binary, exact.
//!
//! It is the one format that carries everything a [`RiskGrid`] holds: the values bit for bit
//! (f32), the cell size, `r_min` and the WGS84 geo-reference. Risk maps have long runs of
//! equal values (no-fly blocks, uniform areas), so the values are run-length encoded when
//! that is smaller. A CRC-32 over the whole file catches garbled bytes; the length fields
//! catch truncation; a format version lets later versions add fields without misreading old
//! files.
//!
//! Layout, all integers and floats little-endian:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `\x89RPM\r\n\x1a\n` (like PNG's: catches text-mode and 7-bit transfers) |
//! | 8 | 2 | format version (u16), currently 1 |
//! | 10 | 2 | flags (u16): bit 0 = geo-reference present; other bits 0 |
//! | 12 | 4 | width (u32) |
//! | 16 | 4 | height (u32) |
//! | 20 | 8 | cell size, m (f64) |
//! | 28 | 8 | r_min (f64) |
//! | 36 | 24 | geo: latitude, longitude (degrees), height (m) of the SW corner (f64 x 3; 0 when absent) |
//! | 60 | 1 | encoding (u8): 0 = raw f32 per cell, 1 = runs |
//! | 61 | 3 | reserved, 0 |
//! | 64 | 8 | payload length in bytes (u64) |
//! | 72 | n | payload: raw = width x height f32, row-major from the top row; runs = repeated (LEB128 u32 count >= 1, f32 value) |
//! | 72 + n | 4 | CRC-32 (IEEE) of bytes 0 .. 72 + n |

use crate::geo::GeoRef;
use crate::grid::{MAX_CELL_SIZE_M, MIN_CELL_SIZE_M, RiskGrid, is_valid_r_min, is_valid_risk};

use super::{FormatError, LoadOptions, Location};

/// The 8 magic bytes every `.rpm` starts with.
pub const MAGIC: [u8; 8] = *b"\x89RPM\r\n\x1a\n";
/// The format version this build writes and reads.
pub const VERSION: u16 = 1;
const HEADER_LEN: usize = 72;
const FLAG_GEO: u16 = 1;
const ENC_RAW: u8 = 0;
const ENC_RUNS: u8 = 1;

/// CRC-32 (IEEE 802.3, reflected, polynomial 0xEDB88320), bitwise: maps are written rarely
/// and a table would be more code than it saves.
pub fn crc32(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in data {
        crc ^= b as u32;
        for _ in 0..8 {
            let mask = (crc & 1).wrapping_neg();
            crc = (crc >> 1) ^ (0xEDB8_8320 & mask);
        }
    }
    !crc
}

fn push_varint(out: &mut Vec<u8>, mut v: u32) {
    loop {
        let byte = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(byte);
            return;
        }
        out.push(byte | 0x80);
    }
}

fn runs_payload(values: &[f32]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < values.len() {
        let v = values[i].to_bits();
        let mut j = i + 1;
        while j < values.len() && values[j].to_bits() == v && j - i < u32::MAX as usize {
            j += 1;
        }
        push_varint(&mut out, (j - i) as u32);
        out.extend_from_slice(&v.to_le_bytes());
        i = j;
    }
    out
}

/// Serialises a grid.
pub fn write(grid: &RiskGrid) -> Vec<u8> {
    let values = grid.values();
    let runs = runs_payload(values);
    let (enc, payload) = if runs.len() < values.len() * 4 {
        (ENC_RUNS, runs)
    } else {
        (
            ENC_RAW,
            values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        )
    };
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len() + 4);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    let geo = grid.geo();
    let flags = if geo.is_some() { FLAG_GEO } else { 0 };
    out.extend_from_slice(&flags.to_le_bytes());
    out.extend_from_slice(&grid.width().to_le_bytes());
    out.extend_from_slice(&grid.height().to_le_bytes());
    out.extend_from_slice(&grid.cell_size_m().to_le_bytes());
    out.extend_from_slice(&grid.r_min().to_le_bytes());
    let (lat, lon, h) = geo.map_or((0.0, 0.0, 0.0), |g| (g.lat_deg, g.lon_deg, g.height_m));
    for x in [lat, lon, h] {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out.push(enc);
    out.extend_from_slice(&[0, 0, 0]);
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&payload);
    let crc = crc32(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

struct Reader<'a> {
    b: &'a [u8],
    file: &'a str,
}

impl Reader<'_> {
    fn take<const N: usize>(&self, at: usize, field: &str) -> Result<[u8; N], FormatError> {
        self.b
            .get(at..at + N)
            .map(|s| s.try_into().unwrap())
            .ok_or_else(|| FormatError::Truncated {
                file: self.file.to_string(),
                at: Location::Byte(self.b.len()),
                field: field.to_string(),
                detail: format!(
                    "{} bytes, the field needs bytes {at}..{}",
                    self.b.len(),
                    at + N
                ),
            })
    }
    fn u16(&self, at: usize, f: &str) -> Result<u16, FormatError> {
        Ok(u16::from_le_bytes(self.take(at, f)?))
    }
    fn u32(&self, at: usize, f: &str) -> Result<u32, FormatError> {
        Ok(u32::from_le_bytes(self.take(at, f)?))
    }
    fn u64(&self, at: usize, f: &str) -> Result<u64, FormatError> {
        Ok(u64::from_le_bytes(self.take(at, f)?))
    }
    fn f64(&self, at: usize, f: &str) -> Result<f64, FormatError> {
        Ok(f64::from_le_bytes(self.take(at, f)?))
    }
    fn bad(&self, at: usize, field: &str, value: String, detail: &str) -> FormatError {
        FormatError::BadValue {
            file: self.file.to_string(),
            at: Location::Byte(at),
            field: field.to_string(),
            value,
            detail: detail.to_string(),
        }
    }
    fn header(&self, at: usize, field: &str, detail: String) -> FormatError {
        FormatError::BadHeader {
            file: self.file.to_string(),
            at: Location::Byte(at),
            field: field.to_string(),
            detail,
        }
    }
}

/// Parses an `.rpm`. `r_min` of the options, when given, replaces the file's (which must still
/// be valid).
pub fn parse(bytes: &[u8], file: &str, opts: &LoadOptions) -> Result<RiskGrid, FormatError> {
    let r = Reader { b: bytes, file };
    let n = bytes.len().min(MAGIC.len());
    if bytes[..n] != MAGIC[..n] {
        return Err(r.header(
            0,
            "magic",
            "not a riskplan .rpm map (the file does not start with \\x89RPM)".into(),
        ));
    }
    // A file cut inside the magic is missing the magic, not the version that follows it.
    r.take::<8>(0, "magic")?;
    let version = r.u16(8, "format version")?;
    if version != VERSION {
        return Err(r.header(
            8,
            "format version",
            format!("version {version} is not supported (this build reads version {VERSION})"),
        ));
    }
    let flags = r.u16(10, "flags")?;
    if flags & !FLAG_GEO != 0 {
        return Err(r.header(10, "flags", format!("unknown flag bits 0x{flags:04x}")));
    }
    let width = r.u32(12, "width")?;
    let height = r.u32(16, "height")?;
    let cell_size = r.f64(20, "cell size")?;
    let file_r_min = r.f64(28, "r_min")?;
    let lat = r.f64(36, "geo latitude")?;
    let lon = r.f64(44, "geo longitude")?;
    let geo_h = r.f64(52, "geo height")?;
    let enc = r.take::<1>(60, "encoding")?[0];
    // Reserved bytes are 0 in version 1: a file that sets one was written for a layout this
    // build does not know, and reading it as version 1 would silently drop what they mean.
    let reserved = r.take::<3>(61, "reserved")?;
    if let Some(k) = reserved.iter().position(|&b| b != 0) {
        return Err(r.bad(
            61 + k,
            "reserved",
            format!("0x{:02x}", reserved[k]),
            "bytes 61 to 63 must be 0 in format version 1",
        ));
    }
    let payload_len = r.u64(64, "payload length")?;
    let end = (HEADER_LEN as u64)
        .checked_add(payload_len)
        .and_then(|e| e.checked_add(4))
        .filter(|&e| e <= usize::MAX as u64)
        .ok_or_else(|| {
            r.bad(
                64,
                "payload length",
                payload_len.to_string(),
                "impossibly large",
            )
        })? as usize;
    if bytes.len() < end {
        return Err(FormatError::Truncated {
            file: file.to_string(),
            at: Location::Byte(bytes.len()),
            field: "payload".into(),
            detail: format!(
                "{} bytes, the header announces {payload_len} bytes of payload ({end} in all)",
                bytes.len()
            ),
        });
    }
    if bytes.len() > end {
        return Err(FormatError::WrongDimensions {
            file: file.to_string(),
            at: Location::Byte(end),
            field: "payload length".into(),
            detail: format!(
                "{} bytes after the checksum the header's length leads to",
                bytes.len() - end
            ),
        });
    }
    let stored = r.u32(end - 4, "checksum")?;
    let actual = crc32(&bytes[..end - 4]);
    if stored != actual {
        return Err(r.bad(
            end - 4,
            "checksum",
            format!("0x{stored:08x}"),
            &format!("the content's CRC-32 is 0x{actual:08x}: the file is corrupted"),
        ));
    }
    if width == 0 || height == 0 || width as u64 * height as u64 > 1 << 31 {
        return Err(r.header(
            12,
            "width x height",
            format!("{width} x {height} is not a valid grid size"),
        ));
    }
    // The rules of `RiskGrid::new`, checked here so that the error names the header field
    // and its byte, not only the grid's complaint.
    if !(cell_size.is_finite() && cell_size > 0.0) {
        return Err(r.bad(
            20,
            "cell size",
            cell_size.to_string(),
            "must be a finite positive number of metres",
        ));
    }
    if !(MIN_CELL_SIZE_M..=MAX_CELL_SIZE_M).contains(&cell_size) {
        return Err(r.bad(
            20,
            "cell size",
            format!("{cell_size:e}"),
            &format!("must lie in the supported range [{MIN_CELL_SIZE_M} m, {MAX_CELL_SIZE_M} m]"),
        ));
    }
    // Checked even when the option replaces it: a file with a bad r_min is broken, and the
    // option does not make it sound.
    if !is_valid_r_min(file_r_min) {
        return Err(r.bad(28, "r_min", file_r_min.to_string(), "must be in (0, 1)"));
    }
    let cells = width as usize * height as usize;
    let payload = &bytes[HEADER_LEN..end - 4];
    let values: Vec<f32> = match enc {
        ENC_RAW => {
            if payload.len() != cells * 4 {
                return Err(FormatError::WrongDimensions {
                    file: file.to_string(),
                    at: Location::Byte(64),
                    field: "payload length".into(),
                    detail: format!(
                        "{} bytes of raw values, {width} x {height} x 4 = {} expected",
                        payload.len(),
                        cells * 4
                    ),
                });
            }
            let values: Vec<f32> = payload
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
                .collect();
            if let Some(i) = values.iter().position(|&v| !is_valid_risk(v)) {
                return Err(bad_risk(file, HEADER_LEN + 4 * i, i, width, values[i], ""));
            }
            values
        }
        ENC_RUNS => decode_runs(payload, cells, file, width, height)?,
        other => {
            return Err(r.header(
                60,
                "encoding",
                format!("unknown encoding {other} (0 = raw, 1 = runs)"),
            ));
        }
    };
    let geo = if flags & FLAG_GEO != 0 {
        if !(lat.is_finite() && lat.abs() <= 90.0) {
            return Err(r.bad(36, "geo latitude", lat.to_string(), "must be in [-90, 90]"));
        }
        if !(lon.is_finite() && lon.abs() <= 180.0) {
            return Err(r.bad(
                44,
                "geo longitude",
                lon.to_string(),
                "must be in [-180, 180]",
            ));
        }
        if !geo_h.is_finite() {
            return Err(r.bad(52, "geo height", geo_h.to_string(), "must be finite"));
        }
        Some(GeoRef {
            lat_deg: lat,
            lon_deg: lon,
            height_m: geo_h,
        })
    } else {
        // "0 when absent": a position without the flag was written by something that meant
        // one, and dropping it would put the map nowhere without a word.
        if let Some((at, field, v)) = [
            (36, "geo latitude", lat),
            (44, "geo longitude", lon),
            (52, "geo height", geo_h),
        ]
        .into_iter()
        .find(|&(_, _, v)| v.to_bits() != 0)
        {
            return Err(r.bad(
                at,
                field,
                v.to_string(),
                "must be 0 when the flags (byte 10) say the map has no geo-reference",
            ));
        }
        None
    };
    let r_min = match opts.r_min {
        // Said to be the option's: the file has an r_min of its own, and a bare
        // "r_min must be in (0, 1)" would send the user looking for a fault in it.
        Some(o) if !is_valid_r_min(o) => {
            return Err(FormatError::BadOption {
                file: file.to_string(),
                option: "r_min".into(),
                detail: format!("{o} must be a number in (0, 1)"),
            });
        }
        o => o.unwrap_or(file_r_min),
    };
    RiskGrid::new(width, height, cell_size, r_min, values)
        .map(|g| g.with_geo(geo))
        .map_err(|e| FormatError::Grid {
            file: file.to_string(),
            error: e,
        })
}

/// A risk-cost that fails [`is_valid_risk`] (checked here, before `RiskGrid::new`, so that the
/// error can name the byte and print the value as the f32 the file holds; the grid's error has
/// it widened to f64, `-0.10000000149011612` for a stored `-0.1`): stored at byte `at`, for the cell of row-major
/// index `i` (the first of its run, for runs).
fn bad_risk(file: &str, at: usize, i: usize, width: u32, v: f32, note: &str) -> FormatError {
    let w = width as usize;
    FormatError::BadValue {
        file: file.to_string(),
        at: Location::Byte(at),
        field: format!("risk-cost at row {}, column {}", i / w, i % w),
        value: v.to_string(),
        detail: format!("must be a number in [0, 1]{note}"),
    }
}

/// Bytes as `0x85 0x80`, for errors about bytes that do not make a value.
fn hex(b: &[u8]) -> String {
    b.iter()
        .map(|x| format!("0x{x:02x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn decode_runs(
    p: &[u8],
    cells: usize,
    file: &str,
    width: u32,
    height: u32,
) -> Result<Vec<f32>, FormatError> {
    // Every malformed run is named by the byte it starts at and shown as what it holds: the
    // count, or the raw bytes where they do not make one.
    let err = |at: usize, field: &str, value: String, detail: String| FormatError::BadValue {
        file: file.to_string(),
        at: Location::Byte(HEADER_LEN + at),
        field: field.into(),
        value,
        detail,
    };
    // The runs are read and counted first and the cells allocated only when they add up:
    // a few forged bytes can announce billions of cells, and that must be an error, not an
    // allocation of gigabytes.
    let mut runs: Vec<(usize, f32)> = Vec::new();
    let mut total: u64 = 0;
    let mut i = 0;
    while i < p.len() {
        let start = i;
        let mut count: u64 = 0;
        let mut shift = 0;
        loop {
            let Some(&b) = p.get(i) else {
                return Err(err(
                    start,
                    "run count",
                    hex(&p[start..]),
                    "runs past the end of the payload (its last byte has the continuation bit 0x80)"
                        .into(),
                ));
            };
            i += 1;
            count |= ((b & 0x7f) as u64) << shift;
            if b & 0x80 == 0 {
                break;
            }
            shift += 7;
            if shift > 28 {
                return Err(err(
                    start,
                    "run count",
                    hex(&p[start..i]),
                    "longer than the 5 bytes of a LEB128 u32".into(),
                ));
            }
        }
        if count == 0 {
            return Err(err(
                start,
                "run count",
                "0".into(),
                "a run covers at least 1 cell".into(),
            ));
        }
        let Some(v) = p.get(i..i + 4) else {
            return Err(err(
                start,
                "run",
                hex(&p[start..]),
                format!(
                    "a run of {count} cells whose value has {} of its 4 bytes before the end of the payload",
                    p.len() - i
                ),
            ));
        };
        let v = f32::from_le_bytes(v.try_into().unwrap());
        let first = total as usize;
        total += count;
        if total > cells as u64 {
            return Err(FormatError::WrongDimensions {
                file: file.to_string(),
                at: Location::Byte(HEADER_LEN + start),
                field: "runs".into(),
                detail: format!(
                    "a run of {count} cells brings them to {total}, more than the {width} x {height} = {cells} cells"
                ),
            });
        }
        if !is_valid_risk(v) {
            let note = format!(" (a run of {count} cells)");
            return Err(bad_risk(file, HEADER_LEN + i, first, width, v, &note));
        }
        i += 4;
        runs.push((count as usize, v));
    }
    if total != cells as u64 {
        return Err(FormatError::WrongDimensions {
            file: file.to_string(),
            at: Location::Byte(HEADER_LEN + p.len()),
            field: "runs".into(),
            detail: format!("{total} cells, {width} x {height} = {cells} expected"),
        });
    }
    let mut out = Vec::with_capacity(cells);
    for (count, v) in runs {
        out.extend(std::iter::repeat_n(v, count));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_check_value() {
        // The standard check value of CRC-32/ISO-HDLC.
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    /// A header, `payload` in runs encoding, and the checksum.
    fn runs_file(width: u32, height: u32, payload: &[u8]) -> Vec<u8> {
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&VERSION.to_le_bytes());
        b.extend_from_slice(&0u16.to_le_bytes());
        b.extend_from_slice(&width.to_le_bytes());
        b.extend_from_slice(&height.to_le_bytes());
        b.extend_from_slice(&5f64.to_le_bytes());
        b.extend_from_slice(&0.01f64.to_le_bytes());
        b.extend_from_slice(&[0; 24]);
        b.extend_from_slice(&[ENC_RUNS, 0, 0, 0]);
        b.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        b.extend_from_slice(payload);
        let crc = crc32(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        b
    }

    #[test]
    fn forged_runs_fail_before_the_cells_are_allocated() {
        // 65536 x 32768 cells announced; the runs give 2^31 - 1 and then 2 more. Decoding the
        // first run eagerly would fill 8 GiB before the second one shows the file is wrong.
        let mut p = Vec::new();
        push_varint(&mut p, u32::MAX >> 1);
        p.extend_from_slice(&0.5f32.to_le_bytes());
        push_varint(&mut p, 2);
        p.extend_from_slice(&0.5f32.to_le_bytes());
        let e = parse(
            &runs_file(65536, 32768, &p),
            "f.rpm",
            &LoadOptions::default(),
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.rpm: byte 81: wrong dimensions: runs: a run of 2 cells brings them to 2147483649, more than the 65536 x 32768 = 2147483648 cells"
        );
        let mut short = Vec::new();
        push_varint(&mut short, 3);
        short.extend_from_slice(&0.5f32.to_le_bytes());
        let e = parse(&runs_file(2, 2, &short), "f.rpm", &LoadOptions::default()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.rpm: byte 77: wrong dimensions: runs: 3 cells, 2 x 2 = 4 expected"
        );
        push_varint(&mut short, 1);
        short.extend_from_slice(&1.0f32.to_le_bytes());
        let g = parse(&runs_file(2, 2, &short), "f.rpm", &LoadOptions::default()).unwrap();
        assert_eq!(g.values(), &[0.5, 0.5, 0.5, 1.0]);
    }

    #[test]
    fn malformed_runs_name_their_byte_and_value() {
        let run = |count: u32, v: f32| {
            let mut p = Vec::new();
            push_varint(&mut p, count);
            p.extend_from_slice(&v.to_le_bytes());
            p
        };
        let parse = |p: &[u8]| {
            parse(&runs_file(2, 2, p), "f.rpm", &LoadOptions::default())
                .unwrap_err()
                .to_string()
        };
        // Each after a good run of 1 cell (payload bytes 0..5): the bad run starts at byte 77.
        let mut p = run(1, 0.5);
        p.extend_from_slice(&[0x85, 0x80]);
        assert_eq!(
            parse(&p),
            "f.rpm: byte 77: bad value \"0x85 0x80\" for run count: runs past the end of the \
             payload (its last byte has the continuation bit 0x80)"
        );
        let mut p = run(1, 0.5);
        p.extend_from_slice(&[0x80; 5]);
        p.extend_from_slice(&0.5f32.to_le_bytes());
        assert_eq!(
            parse(&p),
            "f.rpm: byte 77: bad value \"0x80 0x80 0x80 0x80 0x80\" for run count: longer than \
             the 5 bytes of a LEB128 u32"
        );
        let mut p = run(1, 0.5);
        p.extend_from_slice(&run(0, 0.5));
        assert_eq!(
            parse(&p),
            "f.rpm: byte 77: bad value \"0\" for run count: a run covers at least 1 cell"
        );
        let mut p = run(1, 0.5);
        p.extend_from_slice(&[3, 0x00, 0x00]);
        assert_eq!(
            parse(&p),
            "f.rpm: byte 77: bad value \"0x03 0x00 0x00\" for run: a run of 3 cells whose value \
             has 2 of its 4 bytes before the end of the payload"
        );
        let mut p = run(1, 0.5);
        p.push(3);
        assert_eq!(
            parse(&p),
            "f.rpm: byte 77: bad value \"0x03\" for run: a run of 3 cells whose value has 0 of \
             its 4 bytes before the end of the payload"
        );
    }

    #[test]
    fn varints() {
        let mut v = Vec::new();
        push_varint(&mut v, 300);
        assert_eq!(v, vec![0xac, 0x02]);
    }
}
