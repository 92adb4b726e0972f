//! Geoid undulation grids in PROJ's GeoTIFF layout (the files PROJ's `+geoidgrids` and
//! `vgridshift` read, e.g. IGN's RAF20 `fr_ign_RAF20.tif`): one band of float32 undulations
//! N on a regular longitude/latitude grid (ModelPixelScale, ModelTiepoint), tiled or in strips,
//! uncompressed or deflate, with or without the floating-point predictor (TIFF tech note 3).
//! Bilinear interpolation between the grid nodes, as PROJ does.
//!
//! This small reader serves the converters until the service's geodesy (PROJ) takes over grid
//! handling; it refuses any layout it does not know rather than guessing.

use super::error::FormatError;

/// A geoid undulation grid: N (m) at (lon, lat) in degrees.
#[derive(Debug, Clone, PartialEq)]
pub struct GeoidGrid {
    pub name: String,
    width: usize,
    height: usize,
    /// Longitude and latitude of node (0, 0) (the upper-left), degrees.
    origin: [f64; 2],
    /// Node spacing in longitude and latitude, degrees.
    step: [f64; 2],
    values: Vec<f32>,
}

struct Tiff<'a> {
    b: &'a [u8],
    le: bool,
}

impl Tiff<'_> {
    fn u16(&self, i: usize) -> Option<u16> {
        let s: [u8; 2] = self.b.get(i..i + 2)?.try_into().ok()?;
        Some(if self.le {
            u16::from_le_bytes(s)
        } else {
            u16::from_be_bytes(s)
        })
    }
    fn u32(&self, i: usize) -> Option<u32> {
        let s: [u8; 4] = self.b.get(i..i + 4)?.try_into().ok()?;
        Some(if self.le {
            u32::from_le_bytes(s)
        } else {
            u32::from_be_bytes(s)
        })
    }
    fn f64(&self, i: usize) -> Option<f64> {
        let s: [u8; 8] = self.b.get(i..i + 8)?.try_into().ok()?;
        Some(if self.le {
            f64::from_le_bytes(s)
        } else {
            f64::from_be_bytes(s)
        })
    }
}

/// One IFD entry: type, count and the offset of its value (inline or pointed to).
#[derive(Clone, Copy)]
struct Entry {
    typ: u16,
    count: usize,
    at: usize,
}

impl GeoidGrid {
    /// Reads the first image of a GeoTIFF geoid grid.
    pub fn read(file: &str, bytes: &[u8]) -> Result<Self, FormatError> {
        let bad = |m: &str| FormatError::file(file, format!("geoid grid: {m}"));
        let le = match bytes.get(0..4) {
            Some(b"II*\0") => true,
            Some(b"MM\0*") => false,
            _ => return Err(bad("expected a (classic) TIFF file")),
        };
        let t = Tiff { b: bytes, le };
        let ifd = t.u32(4).ok_or_else(|| bad("truncated"))? as usize;
        let n = t.u16(ifd).ok_or_else(|| bad("truncated"))? as usize;
        let mut entries = std::collections::BTreeMap::new();
        for k in 0..n {
            let e = ifd + 2 + 12 * k;
            let (Some(tag), Some(typ), Some(count)) = (t.u16(e), t.u16(e + 2), t.u32(e + 4)) else {
                return Err(bad("truncated directory"));
            };
            let size = match typ {
                1 | 2 | 6 | 7 => 1,
                3 | 8 => 2,
                4 | 9 | 11 => 4,
                _ => 8,
            } * count as usize;
            let at = if size <= 4 {
                e + 8
            } else {
                t.u32(e + 8).ok_or_else(|| bad("truncated"))? as usize
            };
            entries.insert(
                tag,
                Entry {
                    typ,
                    count: count as usize,
                    at,
                },
            );
        }
        let scalar = |tag: u16| -> Option<usize> {
            let e = entries.get(&tag)?;
            match e.typ {
                3 => t.u16(e.at).map(usize::from),
                4 => t.u32(e.at).map(|v| v as usize),
                _ => None,
            }
        };
        let list = |tag: u16| -> Option<Vec<usize>> {
            let e = entries.get(&tag)?;
            (0..e.count)
                .map(|i| match e.typ {
                    3 => t.u16(e.at + 2 * i).map(usize::from),
                    _ => t.u32(e.at + 4 * i).map(|v| v as usize),
                })
                .collect()
        };
        let doubles = |tag: u16| -> Option<Vec<f64>> {
            let e = entries.get(&tag)?;
            (0..e.count).map(|i| t.f64(e.at + 8 * i)).collect()
        };
        let width = scalar(256).ok_or_else(|| bad("no ImageWidth"))?;
        let height = scalar(257).ok_or_else(|| bad("no ImageLength"))?;
        if scalar(258) != Some(32) || scalar(339).unwrap_or(1) != 3 || scalar(277).unwrap_or(1) != 1
        {
            return Err(bad("expected one band of 32-bit floats"));
        }
        let compression = scalar(259).unwrap_or(1);
        let predictor = scalar(317).unwrap_or(1);
        if !matches!(compression, 1 | 8 | 32946) || !matches!(predictor, 1 | 3) {
            return Err(bad(
                "expected no compression or deflate, no predictor or the floating-point one",
            ));
        }
        let (bw, bh, offsets, counts) = match (scalar(322), scalar(323)) {
            (Some(tw), Some(th)) => (tw, th, list(324), list(325)),
            _ => (width, scalar(278).unwrap_or(height), list(273), list(279)),
        };
        let (offsets, counts) = offsets
            .zip(counts)
            .ok_or_else(|| bad("no tile or strip offsets"))?;
        let scale = doubles(33550).ok_or_else(|| bad("no ModelPixelScale"))?;
        let tie = doubles(33922).ok_or_else(|| bad("no ModelTiepoint"))?;
        if scale.len() < 2 || tie.len() < 6 {
            return Err(bad("short ModelPixelScale or ModelTiepoint"));
        }
        let across = width.div_ceil(bw);
        let mut values = vec![f32::NAN; width * height];
        for (k, (&off, &len)) in offsets.iter().zip(&counts).enumerate() {
            let raw = bytes
                .get(off..off + len)
                .ok_or_else(|| bad("truncated block"))?;
            let data = match compression {
                1 => raw.to_vec(),
                _ => miniz_oxide::inflate::decompress_to_vec_zlib(raw)
                    .map_err(|_| bad("deflate error"))?,
            };
            if data.len() < bw * bh * 4 {
                return Err(bad("short block"));
            }
            let (by, bx) = (k / across, k % across);
            for r in 0..bh {
                let row = &data[r * bw * 4..(r + 1) * bw * 4];
                let decoded: Vec<f32> = if predictor == 3 {
                    // Bytes differenced along the row, then stored most significant byte plane first.
                    let mut acc = row.to_vec();
                    for i in 1..acc.len() {
                        acc[i] = acc[i].wrapping_add(acc[i - 1]);
                    }
                    (0..bw)
                        .map(|j| {
                            f32::from_be_bytes([
                                acc[j],
                                acc[j + bw],
                                acc[j + 2 * bw],
                                acc[j + 3 * bw],
                            ])
                        })
                        .collect()
                } else {
                    row.chunks_exact(4)
                        .map(|c| {
                            let a = [c[0], c[1], c[2], c[3]];
                            if le {
                                f32::from_le_bytes(a)
                            } else {
                                f32::from_be_bytes(a)
                            }
                        })
                        .collect()
                };
                let gy = by * bh + r;
                if gy >= height {
                    break;
                }
                for (j, v) in decoded.iter().enumerate() {
                    let gx = bx * bw + j;
                    if gx < width {
                        values[gy * width + gx] = *v;
                    }
                }
            }
        }
        // GTRasterTypeGeoKey (1025): 1 PixelIsArea (the default: node (0, 0) at the centre of
        // the first pixel), 2 PixelIsPoint (node (0, 0) at the tie point).
        let keys = list(34735).unwrap_or_default();
        let area = keys
            .chunks_exact(4)
            .skip(1)
            .find(|k| k[0] == 1025)
            .is_none_or(|k| k[3] != 2);
        let half = if area { 0.5 } else { 0.0 };
        let origin = [
            tie[3] + (half - tie[0]) * scale[0],
            tie[4] - (half - tie[1]) * scale[1],
        ];
        Ok(Self {
            name: file.to_string(),
            width,
            height,
            origin,
            step: [scale[0], scale[1]],
            values,
        })
    }

    /// N (m) at longitude, latitude (degrees), bilinear; `None` outside the grid.
    pub fn undulation(&self, lon: f64, lat: f64) -> Option<f64> {
        let x = (lon - self.origin[0]) / self.step[0];
        let y = (self.origin[1] - lat) / self.step[1];
        if x < 0.0 || y < 0.0 {
            return None;
        }
        let (j, i) = (x.floor() as usize, y.floor() as usize);
        if j + 1 >= self.width || i + 1 >= self.height {
            return None;
        }
        let (fx, fy) = (x - j as f64, y - i as f64);
        let v = |i: usize, j: usize| self.values[i * self.width + j] as f64;
        let n = v(i, j) * (1.0 - fx) * (1.0 - fy)
            + v(i, j + 1) * fx * (1.0 - fy)
            + v(i + 1, j) * (1.0 - fx) * fy
            + v(i + 1, j + 1) * fx * fy;
        n.is_finite().then_some(n)
    }
}
