//! Query-string parameters of `POST /v1/query` and `POST /v1/pose`, parsed
//! strictly: an unknown, repeated or malformed parameter is a 400 naming it,
//! and every count is bounded so no request can ask for an allocation or an
//! amount of work the server cannot give.

use crate::index::Method;
use crate::pose::input::{checked_intrinsics, CropBox};
use crate::pose::pnp::Intrinsics;

use super::error::ApiError;

/// Most models one query may ask for (`k`).
pub const MAX_K: usize = 1000;
/// Most grid viewpoints one query may search.
pub const MAX_VIEWPOINTS: usize = 64;
/// Most candidates one query may re-render online (`rerank`; each is a render
/// and a depth-network pass).
pub const MAX_RERANK: usize = 100;
/// Most candidates one query may verify by silhouette.
pub const MAX_VERIFY: usize = 10_000;
/// Largest HNSW beam width.
pub const MAX_EF: usize = 10_000;
/// The library's limits on boxes and cameras (`pose::input`), which every
/// pose caller shares.
pub use crate::pose::input::{BOX_REACH, FOCAL_RANGE};

/// Where the object is in the image, and the image's camera: the same
/// defaults as `viewdex query` / `viewdex pose` (`--bbox`, `--framed`,
/// `--focal`, `--principal`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CropParams {
    /// `box=x0,y0,x1,y1` (default: the whole image, or with `framed` the
    /// crop's own framing).
    pub bbox: Option<[f64; 4]>,
    pub framed: bool,
    /// Restrict to this category (its pose head and, for queries, its rows).
    pub category: Option<String>,
    /// Focal lengths and principal point, pixels (defaults: 1.2 × the longer
    /// image side, `fy` = `fx`, the image centre).
    pub fx: Option<f64>,
    pub fy: Option<f64>,
    pub cx: Option<f64>,
    pub cy: Option<f64>,
}

impl CropParams {
    /// The box to crop in an image of `width` × `height`.
    pub fn box_for(&self, width: u32, height: u32) -> [f64; 4] {
        match self.bbox {
            Some(b) => b,
            None if self.framed => crate::pose::estimate::framed_box(width, height),
            None => [0.0, 0.0, width as f64, height as f64],
        }
    }

    /// [`box_for`](Self::box_for), refusing a box the crop cannot sensibly
    /// be taken from ([`CropBox::new`]: sides under one pixel, no overlap
    /// with the image, corners more than [`BOX_REACH`] image sizes away);
    /// the library refuses the same boxes, this names them before any work.
    pub fn checked_box(&self, width: u32, height: u32) -> Result<[f64; 4], ApiError> {
        CropBox::new(self.box_for(width, height), width, height)
            .map(CropBox::px)
            .map_err(|e| ApiError::bad(e.to_string()))
    }

    /// [`intrinsics`](Self::intrinsics), refusing a camera far from any real
    /// one for this image ([`checked_intrinsics`]: focal lengths outside
    /// [`FOCAL_RANGE`] times its longer side, a principal point too far
    /// away), where PnP's arithmetic degenerates.
    pub fn checked_intrinsics(&self, width: u32, height: u32) -> Result<Intrinsics, ApiError> {
        checked_intrinsics(self.intrinsics(width, height), width, height)
            .map_err(|e| ApiError::bad(e.to_string()))
    }

    /// The camera of an image of `width` × `height`.
    pub fn intrinsics(&self, width: u32, height: u32) -> Intrinsics {
        let fx = self.fx.unwrap_or(1.2 * width.max(height) as f64);
        Intrinsics {
            fx,
            fy: self.fy.unwrap_or(fx),
            cx: self.cx.unwrap_or(width as f64 / 2.0),
            cy: self.cy.unwrap_or(height as f64 / 2.0),
        }
    }
}

/// How to search, beyond the crop: `k`, `viewpoints`, `search` (`exact` or
/// `hnsw`), `ef`, `rerank`, `verify`, `refine` (the flags of `viewdex query`).
#[derive(Clone, Debug, PartialEq)]
pub struct QueryParams {
    pub crop: CropParams,
    pub k: usize,
    pub viewpoints: usize,
    pub hnsw: bool,
    pub ef: usize,
    pub rerank: usize,
    pub verify: usize,
    pub refine: bool,
}

impl Default for QueryParams {
    /// `viewdex query`'s defaults.
    fn default() -> Self {
        QueryParams {
            crop: CropParams::default(),
            k: 5,
            viewpoints: 1,
            hnsw: false,
            ef: 64,
            rerank: 0,
            verify: 0,
            refine: false,
        }
    }
}

impl QueryParams {
    /// The search method (HNSW's beam at least `k`, as `viewdex query`).
    pub fn method(&self) -> Method {
        if self.hnsw {
            Method::Hnsw {
                ef: self.ef.max(self.k),
            }
        } else {
            Method::Exact
        }
    }
}

const CROP_KEYS: &[&str] = &["box", "framed", "category", "fx", "fy", "cx", "cy"];
const QUERY_KEYS: &[&str] = &[
    "k",
    "viewpoints",
    "search",
    "ef",
    "rerank",
    "verify",
    "refine",
];

/// The parameters of `POST /v1/pose`.
pub fn parse_pose(query: Option<&str>) -> Result<CropParams, ApiError> {
    let pairs = pairs(query, &[CROP_KEYS])?;
    crop(&pairs)
}

/// The parameters of `POST /v1/query`.
pub fn parse_query(query: Option<&str>) -> Result<QueryParams, ApiError> {
    let pairs = pairs(query, &[CROP_KEYS, QUERY_KEYS])?;
    let mut q = QueryParams {
        crop: crop(&pairs)?,
        ..QueryParams::default()
    };
    for (key, value) in &pairs {
        let v = value.as_str();
        match key.as_str() {
            "k" => q.k = count(key, v, 1, MAX_K)?,
            "viewpoints" => q.viewpoints = count(key, v, 1, MAX_VIEWPOINTS)?,
            "ef" => q.ef = count(key, v, 1, MAX_EF)?,
            "rerank" => q.rerank = count(key, v, 0, MAX_RERANK)?,
            "verify" => q.verify = count(key, v, 0, MAX_VERIFY)?,
            "refine" => q.refine = flag(key, v)?,
            "search" => {
                q.hnsw = match v {
                    "exact" => false,
                    "hnsw" => true,
                    _ => return Err(ApiError::bad(format!("search={v}: expected exact or hnsw"))),
                }
            }
            _ => {}
        }
    }
    Ok(q)
}

fn crop(pairs: &[(String, String)]) -> Result<CropParams, ApiError> {
    let mut c = CropParams::default();
    for (key, value) in pairs {
        let v = value.as_str();
        match key.as_str() {
            "box" => c.bbox = Some(bbox(v)?),
            "framed" => c.framed = flag(key, v)?,
            "category" => {
                if v.is_empty() {
                    return Err(ApiError::bad("category: empty name"));
                }
                c.category = Some(v.to_string());
            }
            "fx" => c.fx = Some(positive(key, v)?),
            "fy" => c.fy = Some(positive(key, v)?),
            "cx" => c.cx = Some(finite(key, v)?),
            "cy" => c.cy = Some(finite(key, v)?),
            _ => {}
        }
    }
    if c.framed && c.bbox.is_some() {
        return Err(ApiError::bad(
            "framed and box exclude each other: framed takes the whole image as an already framed crop",
        ));
    }
    Ok(c)
}

/// The decoded `key=value` pairs, refusing unknown and repeated keys.
fn pairs(query: Option<&str>, known: &[&[&str]]) -> Result<Vec<(String, String)>, ApiError> {
    let mut out: Vec<(String, String)> = Vec::new();
    for part in query.unwrap_or("").split('&').filter(|p| !p.is_empty()) {
        let (k, v) = part.split_once('=').unwrap_or((part, ""));
        let (k, v) = (decode(k)?, decode(v)?);
        if !known.iter().any(|set| set.contains(&k.as_str())) {
            let all: Vec<&str> = known.iter().flat_map(|s| s.iter().copied()).collect();
            return Err(ApiError::bad(format!(
                "unknown parameter {k:?} (known: {})",
                all.join(", ")
            )));
        }
        if out.iter().any(|(seen, _)| *seen == k) {
            return Err(ApiError::bad(format!("parameter {k:?} given twice")));
        }
        out.push((k, v));
    }
    Ok(out)
}

/// `application/x-www-form-urlencoded` decoding: `+` is a space, `%XX` a byte.
fn decode(s: &str) -> Result<String, ApiError> {
    let spaced = s.replace('+', " ");
    percent_encoding::percent_decode_str(&spaced)
        .decode_utf8()
        .map(|c| c.into_owned())
        .map_err(|_| ApiError::bad(format!("{s:?}: not UTF-8 once percent-decoded")))
}

fn bbox(s: &str) -> Result<[f64; 4], ApiError> {
    let bad = || {
        ApiError::bad(format!(
            "box={s}: expected four finite numbers x0,y0,x1,y1 (pixels) with x1 > x0 and y1 > y0"
        ))
    };
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    if v.len() != 4 || v.iter().any(|x| !x.is_finite()) || v[2] <= v[0] || v[3] <= v[1] {
        return Err(bad());
    }
    Ok([v[0], v[1], v[2], v[3]])
}

fn count(key: &str, s: &str, lo: usize, hi: usize) -> Result<usize, ApiError> {
    match s.parse::<usize>() {
        Ok(n) if (lo..=hi).contains(&n) => Ok(n),
        _ => Err(ApiError::bad(format!(
            "{key}={s}: expected a whole number in {lo}..={hi}"
        ))),
    }
}

fn finite(key: &str, s: &str) -> Result<f64, ApiError> {
    match s.trim().parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        _ => Err(ApiError::bad(format!(
            "{key}={s}: expected a finite number (pixels)"
        ))),
    }
}

fn positive(key: &str, s: &str) -> Result<f64, ApiError> {
    match finite(key, s) {
        Ok(x) if x > 0.0 => Ok(x),
        _ => Err(ApiError::bad(format!(
            "{key}={s}: expected a positive number (pixels)"
        ))),
    }
}

fn flag(key: &str, s: &str) -> Result<bool, ApiError> {
    match s {
        "" | "1" | "true" | "yes" => Ok(true),
        "0" | "false" | "no" => Ok(false),
        _ => Err(ApiError::bad(format!("{key}={s}: expected true or false"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_cli_s() {
        let q = parse_query(None).unwrap();
        assert_eq!(q, QueryParams::default());
        assert_eq!(q.method(), Method::Exact);
        let k = q.crop.intrinsics(64, 48);
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (76.8, 76.8, 32.0, 24.0));
        assert_eq!(q.crop.box_for(64, 48), [0.0, 0.0, 64.0, 48.0]);
    }

    #[test]
    fn parses_every_parameter() {
        let q = parse_query(Some(
            "box=1,2,30.5,40&category=dining%20table&k=3&viewpoints=2&search=hnsw&ef=8&rerank=4&verify=9&refine=1&fx=100&cx=5&cy=6",
        ))
        .unwrap();
        assert_eq!(q.crop.bbox, Some([1.0, 2.0, 30.5, 40.0]));
        assert_eq!(q.crop.category.as_deref(), Some("dining table"));
        assert_eq!((q.k, q.viewpoints, q.rerank, q.verify), (3, 2, 4, 9));
        assert!(q.refine);
        assert_eq!(q.method(), Method::Hnsw { ef: 8 });
        let k = q.crop.intrinsics(64, 64);
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (100.0, 100.0, 5.0, 6.0));
        let framed = parse_pose(Some("framed")).unwrap();
        assert!(framed.framed);
    }

    #[test]
    fn bad_input_names_the_parameter() {
        for (q, want) in [
            ("box=1,2,3", "box=1,2,3"),
            ("box=5,5,1,1", "x1 > x0"),
            ("box=a,b,c,d", "box="),
            ("box=0,0,NaN,4", "finite"),
            ("k=0", "k=0"),
            ("k=1000000000000", "k=1000000000000"),
            ("k=-1", "k=-1"),
            ("rerank=101", "0..=100"),
            ("fx=0", "fx=0"),
            ("cx=inf", "cx=inf"),
            ("search=fast", "exact or hnsw"),
            ("refine=maybe", "refine=maybe"),
            ("kk=1", "unknown parameter \"kk\""),
            ("k=1&k=2", "twice"),
            ("framed&box=0,0,1,1", "exclude"),
            ("category=", "category"),
            ("category=%FF", "UTF-8"),
        ] {
            let e = parse_query(Some(q)).unwrap_err();
            assert_eq!(e.status.as_u16(), 400, "{q}");
            assert!(e.message.contains(want), "{q}: {}", e.message);
        }
        // Boxes are checked against the image once its size is known.
        for (q, want) in [
            ("box=0,0,0.5,10", "at least 1 pixel"),
            ("box=0,0,1e-300,1e-300", "at least 1 pixel"),
            ("box=100,100,200,200", "does not overlap the 64×48 image"),
            ("box=-1e300,0,1e300,5", "image sizes beyond"),
        ] {
            let e = parse_query(Some(q))
                .unwrap()
                .crop
                .checked_box(64, 48)
                .unwrap_err();
            assert!(e.message.contains(want), "{q}: {}", e.message);
        }
        for (q, want) in [
            (
                "fx=1e300",
                "fx=1e300: expected a focal length from 0.64 to 64000",
            ),
            ("fy=0.5", "fy=0.5"),
            ("cx=1e300", "cx=1e300"),
            ("cy=-700", "cy=-700.0"),
        ] {
            let e = parse_query(Some(q))
                .unwrap()
                .crop
                .checked_intrinsics(64, 48)
                .unwrap_err();
            assert!(e.message.contains(want), "{q}: {}", e.message);
        }
        let c = parse_query(Some("fx=64000&cx=-640&cy=704")).unwrap().crop;
        assert!(c.checked_intrinsics(64, 48).is_ok());
        let c = parse_query(Some("box=-5,-5,70,50")).unwrap().crop;
        assert_eq!(c.checked_box(64, 48).unwrap(), [-5.0, -5.0, 70.0, 50.0]);
        // The pose route takes the crop's parameters only.
        let e = parse_pose(Some("k=3")).unwrap_err();
        assert!(e.message.contains("unknown parameter"), "{}", e.message);
    }
}
