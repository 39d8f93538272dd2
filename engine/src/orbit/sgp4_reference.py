#!/usr/bin/env python3
"""Reference numbers for engine/src/orbit/tests.rs (independent SGP4 implementation).

Run:  python3 -m venv /tmp/venv-sgp4 && /tmp/venv-sgp4/bin/pip install 'sgp4==2.*'
      /tmp/venv-sgp4/bin/python engine/src/orbit/sgp4_reference.py
Versions used for the pasted numbers: python 3.11.7, sgp4 2.27 (accelerated C++).

TEME: Satrec.twoline2rv(l1, l2, WGS72) (OMM: sgp4.omm.initialize) then sgp4(jd, fr).
ECEF: rotation by GMST, IAU 1982 (Vallado's gstime, as sgp4.propagation.gstime), UT1 = UTC,
      with the Julian centuries computed from exact integer days + seconds since J2000 noon;
      v_ecef = R v - w x r_ecef, w = 7.292115e-5 rad/s.
Geodetic WGS84: fixed-point iteration on latitude to convergence (not Bowring's method
      that the Rust code uses); sphere: geocentric latitude, R = 6371 km.
"""
import datetime as dt
import json
import math
import sys

import sgp4
from sgp4 import omm
from sgp4.api import WGS72, Satrec, jday

A = 6378137.0
F = 1.0 / 298.257223563
E2 = F * (2.0 - F)
W = 7.292115e-5
J2000 = dt.datetime(2000, 1, 1, 12, 0, 0)


def gmst(t):
    d = t - J2000
    c = (d.days + (d.seconds + d.microseconds * 1e-6) / 86400.0) / 36525.0
    temp = -6.2e-6 * c**3 + 0.093104 * c**2 + (876600.0 * 3600 + 8640184.812866) * c + 67310.54841
    return (temp * math.pi / 180.0 / 240.0) % (2 * math.pi)


def geodetic_wgs84(x, y, z):
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1 - E2))
    for _ in range(100):
        n = A / math.sqrt(1 - E2 * math.sin(lat) ** 2)
        h = p / math.cos(lat) - n
        new = math.atan2(z, p * (1 - E2 * n / (n + h)))
        if abs(new - lat) < 1e-15:
            lat = new
            break
        lat = new
    n = A / math.sqrt(1 - E2 * math.sin(lat) ** 2)
    h = p / math.cos(lat) - n
    return math.degrees(lat), math.degrees(lon), h


def case(name, sat, t):
    jd, fr = jday(t.year, t.month, t.day, t.hour, t.minute, t.second + t.microsecond * 1e-6)
    e, r, v = sat.sgp4(jd, fr)
    assert e == 0
    r = [c * 1000 for c in r]
    v = [c * 1000 for c in v]
    th = gmst(t)
    c, s = math.cos(th), math.sin(th)
    re = [c * r[0] + s * r[1], -s * r[0] + c * r[1], r[2]]
    ve = [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]]
    ve = [ve[0] + W * re[1], ve[1] - W * re[0], ve[2]]
    lat, lon, h = geodetic_wgs84(*re)
    rs = math.sqrt(sum(q * q for q in re))
    slat = math.degrees(math.atan2(re[2], math.hypot(re[0], re[1])))
    print(f"    // {name}")
    print(f"    Ref {{ pos_teme_m: [{r[0]:.4f}, {r[1]:.4f}, {r[2]:.4f}], vel_teme_m_s: [{v[0]:.7f}, {v[1]:.7f}, {v[2]:.7f}],")
    print(f"          pos_ecef_m: [{re[0]:.4f}, {re[1]:.4f}, {re[2]:.4f}], vel_ecef_m_s: [{ve[0]:.7f}, {ve[1]:.7f}, {ve[2]:.7f}],")
    print(f"          wgs84_deg_m: [{lat:.10f}, {lon:.10f}, {h:.4f}], sphere_deg_m: [{slat:.10f}, {math.degrees(math.atan2(re[1], re[0])):.10f}, {rs - 6371000.0:.4f}] }},")


def tle(l1, l2):
    # The 2017 history writes explicit '+' signs in columns 34, 45, 54; blank them as the Rust parser does.
    l1 = "".join(" " if (i in (33, 44, 53) and ch == "+") else ch for i, ch in enumerate(l1))
    return Satrec.twoline2rv(l1, l2, WGS72)


def main():
    print(f"// python {sys.version.split()[0]}, sgp4 {sgp4.__version__}")
    case("2017 Space-Track history, 17023.63312707 ('+' signs), 2017-01-24T03:00:00Z",
         tle("1 25544U 98067A   17023.63312707 +.00004251 +00000-0 +71414-4 0  9995",
             "2 25544 051.6447 038.9362 0007650 112.0743 353.1241 15.54132975039278"),
         dt.datetime(2017, 1, 24, 3, 0, 0))
    case("2017 Space-Track history, 17021.11333109, 2017-01-25T12:00:00Z (+4.4 d)",
         tle("1 25544U 98067A   17021.11333109  .00003352  00000-0  57922-4 0  9994",
             "2 25544  51.6449  51.4948 0007734 104.2756 293.7357 15.54106490 38886"),
         dt.datetime(2017, 1, 25, 12, 0, 0))
    case("quoted 22261.04293564 at ISS067-E-364481, 2022-09-17T09:44:49.030Z",
         tle("1 25544U 98067A   22261.04293564  .00008098  00000-0  14900-3 0  9998",
             "2 25544  51.6433 236.5547 0002449 262.4353 208.9254 15.50138447359588"),
         dt.datetime(2022, 9, 17, 9, 44, 49, 30000))
    case("quoted 17253.93837963 at ISS053-E-13244, 2017-09-10T01:14:26Z",
         tle("1 25544U 98067A   17253.93837963  .00001150  00000-0  24585-4 0  9991",
             "2 25544  51.6444 330.8522 0003796 258.3764  78.6882 15.54163465 75088"),
         dt.datetime(2017, 9, 10, 1, 14, 26))
    case("quoted 12085.20387446 at ISS030-E-184140, 2012-03-28T15:46:41.160Z (+3.45 d)",
         tle("1 25544U 98067A   12085.20387446  .00017924  00000-0  22587-3 0  2432",
             "2 25544  51.6423 183.0335 0016084 193.8608 250.6436 15.59550052764921"),
         dt.datetime(2012, 3, 28, 15, 46, 41, 160000))
    sets = json.load(open(sys.argv[1] if len(sys.argv) > 1 else
                          "/work/shared/data/tle/iss_25544_omm_celestrak_2024-09-15_2025-03-09.json"))
    o = [s for s in sets if s["EPOCH"] == "2024-10-20T02:29:53.999808"][0]
    sat = Satrec()
    omm.initialize(sat, {k: str(v) for k, v in o.items()})
    case("CelesTrak OMM 2024-10-20T02:29:53.999808 at ISS072-E-118384, 2024-10-20T01:04:10.440Z", sat,
         dt.datetime(2024, 10, 20, 1, 4, 10, 440000))
    case("from_omm TLE 24294.10409722 at ISS072-E-118493, 2024-10-20T01:04:30.440Z",
         tle("1 25544U 98067A   24294.10409722  .00022758  00000-0  40362-3 0  9998",
             "2 25544  51.6402  56.6583 0009426  87.2456 253.3897 15.50099278477917"),
         dt.datetime(2024, 10, 20, 1, 4, 30, 440000))


if __name__ == "__main__":
    main()
