//! Geographic coordinates to the scene's metres: the origin, UTM, the resolved projection.

use super::*;

/// WGS84 semi-major axis, metres.
pub(super) const WGS84_A: f64 = 6_378_137.0;
/// WGS84 flattening.
pub(super) const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// UTM's scale on the central meridian.
pub(super) const UTM_K0: f64 = 0.9996;
/// UTM's false easting, metres.
pub(super) const UTM_FALSE_EASTING: f64 = 500_000.0;

/// The UTM zone (1–60) that holds longitude `lon` (degrees), without the Norway / Svalbard
/// exceptions.
pub fn utm_zone(lon: f64) -> u8 {
    let z = ((lon + 180.0) / 6.0).floor() + 1.0;
    z.clamp(1.0, 60.0) as u8
}

/// UTM (easting, northing) in metres of (`lat`, `lon`) degrees in `zone`, northern-hemisphere
/// convention (500 km false easting, no false northing: south of the equator northing is
/// negative). Krüger's series to sixth order in n (Karney 2011).
pub fn utm_forward(lat: f64, lon: f64, zone: u8) -> (f64, f64) {
    let n = WGS84_F / (2.0 - WGS84_F);
    let (n2, n3) = (n * n, n * n * n);
    let (n4, n5, n6) = (n3 * n, n3 * n2, n3 * n3);
    let big_a = WGS84_A / (1.0 + n) * (1.0 + n2 / 4.0 + n4 / 64.0 + n6 / 256.0);
    let alpha = [
        n / 2.0 - 2.0 * n2 / 3.0 + 5.0 * n3 / 16.0 + 41.0 * n4 / 180.0 - 127.0 * n5 / 288.0 + 7891.0 * n6 / 37800.0,
        13.0 * n2 / 48.0 - 3.0 * n3 / 5.0 + 557.0 * n4 / 1440.0 + 281.0 * n5 / 630.0 - 1_983_433.0 * n6 / 1_935_360.0,
        61.0 * n3 / 240.0 - 103.0 * n4 / 140.0 + 15061.0 * n5 / 26880.0 + 167_603.0 * n6 / 181_440.0,
        49561.0 * n4 / 161_280.0 - 179.0 * n5 / 168.0 + 6_601_661.0 * n6 / 7_257_600.0,
        34729.0 * n5 / 80640.0 - 3_418_889.0 * n6 / 1_995_840.0,
        212_378_941.0 * n6 / 319_334_400.0,
    ];
    let lon0 = (6.0 * f64::from(zone) - 183.0).to_radians();
    let (phi, dlambda) = (lat.to_radians(), lon.to_radians() - lon0);
    let c = 2.0 * n.sqrt() / (1.0 + n);
    let s = phi.sin();
    let t = (s.atanh() - c * (c * s).atanh()).sinh();
    let xi = t.atan2(dlambda.cos());
    let eta = (dlambda.sin() / (1.0 + t * t).sqrt()).atanh();
    let (mut e, mut nn) = (eta, xi);
    for (j, a) in alpha.iter().enumerate() {
        let k = 2.0 * (j + 1) as f64;
        e += a * (k * xi).cos() * (k * eta).sinh();
        nn += a * (k * xi).sin() * (k * eta).cosh();
    }
    (UTM_FALSE_EASTING + UTM_K0 * big_a * e, UTM_K0 * big_a * nn)
}

/// A projection resolved against the map: what to subtract and how to project.
pub(super) enum Resolved {
    Utm { zone: u8, east: f64, north: f64 },
    LocalXy,
}

impl Resolved {
    pub(super) fn describe(&self, projection: &Projection) -> String {
        match (self, projection) {
            (Resolved::LocalXy, _) => "local_x / local_y tags".into(),
            (Resolved::Utm { zone, .. }, Projection::Auto(o) | Projection::Utm(o)) => {
                format!("UTM zone {zone} (WGS84) about lat {}, lon {}", o.lat, o.lon)
            }
            (Resolved::Utm { zone, east, north }, _) => format!("UTM zone {zone} (WGS84) minus E {east}, N {north}"),
        }
    }
}

pub(super) fn resolve(projection: &Projection, map: &OsmMap, source: &Path) -> Result<Resolved> {
    let utm_about = |o: &GeoOrigin| -> Result<Resolved> {
        if !o.lat.is_finite() || !o.lon.is_finite() || !(-90.0..=90.0).contains(&o.lat) {
            return Err(FormatError::key(source, "origin", format!("not a usable origin: {}, {}", o.lat, o.lon)));
        }
        let zone = utm_zone(o.lon);
        let (east, north) = utm_forward(o.lat, o.lon, zone);
        Ok(Resolved::Utm { zone, east, north })
    };
    match projection {
        Projection::Utm(o) => utm_about(o),
        Projection::Auto(o) => {
            if !map.nodes.is_empty() && map.nodes.values().all(|n| n.local.is_some()) {
                Ok(Resolved::LocalXy)
            } else {
                utm_about(o)
            }
        }
        Projection::UtmOffset { zone, easting, northing } => {
            if !(1..=60).contains(zone) || !easting.is_finite() || !northing.is_finite() {
                return Err(FormatError::key(source, "origin", format!("not a usable UTM origin: zone {zone}")));
            }
            Ok(Resolved::Utm { zone: *zone, east: *easting, north: *northing })
        }
        Projection::LocalXy => Ok(Resolved::LocalXy),
    }
}
