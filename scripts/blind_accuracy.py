#!/usr/bin/env python3
"""Tabulate the blind-pointing measurement of scripts/blind_accuracy.sh.

For every frame of OUT/scene_*: the scene (truth.json), the orient stage's
outcome (orient/<id>.json or the rejection in orient.log) and its error
against the truth, and the blind solver's hypotheses (blind/<id>/blind.json
from `issgeo solve`) with their errors; a cause for every frame not within
0.5 deg. Writes OUT/frames.tsv and OUT/summary.txt (standard library only).
"""
import glob, json, math, os, sys

OK_DEG = 0.5


def rot(cols9):  # column-major 3x3 -> rows
    return [[cols9[c * 3 + r] for c in range(3)] for r in range(3)]


def angle_deg(a, b):
    tr = sum(a[r][c] * b[r][c] for r in range(3) for c in range(3))
    return math.degrees(math.acos(max(-1.0, min(1.0, (tr - 1.0) / 2.0))))


def main(out):
    rows = []
    for d in sorted(glob.glob(os.path.join(out, "scene_*"))):
        truth = json.load(open(os.path.join(d, "truth.json")))
        p = truth["scene"]["params"]
        extra = {f["id"]: f for f in truth["scene"]["frames"]}
        log = open(os.path.join(d, "orient.log")).read() if os.path.exists(os.path.join(d, "orient.log")) else ""
        for f in truth["frames"]:
            fid = f["id"]
            c = f["rot_cam_to_ecef_cols"]
            t = [[c[k][r] for k in range(3)] for r in range(3)]
            rec_path = os.path.join(d, "orient", fid + ".json")
            orient_err, method, reason = None, "", ""
            if os.path.exists(rec_path):
                rec = json.load(open(rec_path))
                orient_err = angle_deg(rot(rec["rot_cam_to_ecef"]), t)
                method = rec["method"]
            else:
                line = [l for l in log.splitlines() if l.startswith(fid)]
                reason = line[0].split("rejected", 1)[-1].strip() if line else "not measured"
            bj = os.path.join(d, "blind", fid, "blind.json")
            hyps, lights, limb = [], None, None
            if os.path.exists(bj):
                b = json.load(open(bj))
                hyps = [angle_deg(rot(h["rot_cam_to_ecef"]), t) for h in b.get("hypotheses", [])]
                dg = b.get("diagnostics", {})
                lights, limb = dg.get("light_sources"), dg.get("limb_points") is not None
            top = hyps[0] if hyps else None
            best = min(hyps) if hyps else None
            pp = extra[fid]["principal_point_angle_deg"]
            if orient_err is not None and orient_err <= OK_DEG:
                cause = "ok"
            elif orient_err is not None:
                cause = "wrong pointing accepted (%s)" % method
            elif reason == "not measured":
                cause = "not measured (orient did not run)"
            elif "light sources found" in reason:
                cause = "no lights: " + reason.split("no pointing: ", 1)[-1]
            elif best is not None and best <= 1.0:
                cause = "right hypothesis (#%d, %.2f deg), verification failed" % (hyps.index(best), best)
            elif hyps:
                cause = "wrong hypotheses (best %.1f deg)" % best
            else:
                cause = "blind solver: no hypothesis"
            rows.append(dict(
                frame=fid, region=p["region"], focal_mm=round(p["focal_mm"]), width_px=p["width_px"],
                yaw=round(p["yaw_deg"]), pitch=round(p["pitch_deg"]), roll=round(p["roll_deg"]),
                cloud=round(extra[fid]["cloud_fraction"], 2), earth=round(f["earth_fraction"], 2),
                structure=p["structure_corner"] is not None, pp_deg=round(pp, 2),
                lights=lights, limb=limb,
                orient_err_deg=None if orient_err is None else round(orient_err, 3),
                blind_top_err_deg=None if top is None else round(top, 3),
                blind_best_err_deg=None if best is None else round(best, 3),
                cause=cause, reason=reason[:300]))
    keys = list(rows[0].keys()) if rows else []
    with open(os.path.join(out, "frames.tsv"), "w") as fh:
        fh.write("\t".join(keys) + "\n")
        for r in rows:
            fh.write("\t".join(str(r[k]) for k in keys) + "\n")
    any1 = sum(r["blind_best_err_deg"] is not None and r["blind_best_err_deg"] <= 1.0 for r in rows)
    top_ok = sum(r["blind_top_err_deg"] is not None and r["blind_top_err_deg"] <= OK_DEG for r in rows)
    rows_all = rows
    rows = [r for r in rows if not r["cause"].startswith("not measured")]
    n = len(rows)
    ok = sum(r["cause"] == "ok" for r in rows)
    lit = [r for r in rows if not r["cause"].startswith("no lights")]
    errs = sorted(r["orient_err_deg"] for r in rows if r["orient_err_deg"] is not None)
    causes = {}
    for r in rows:
        k = r["cause"].split(" (")[0].split(":")[0]
        causes[k] = causes.get(k, 0) + 1
    q = lambda v, x: "-" if not v else "%.3f" % v[round((len(v) - 1) * x)]
    lines = [
        "orient stage measured on %d frames in %d scenes" % (n, len({r["frame"][:-2] for r in rows})),
        "orient stage within %.1f deg: %d of %d (%.0f %%); of the %d frames with lights: %d (%.0f %%)"
        % (OK_DEG, ok, n, 100.0 * ok / max(n, 1), len(lit), ok, 100.0 * ok / max(len(lit), 1)),
        "orient errors of the %d oriented frames: min %s, median %s, max %s deg"
        % (len(errs), q(errs, 0), q(errs, 0.5), q(errs, 1)),
        "blind solver alone (issgeo solve on %d of %d frames): top hypothesis within %.1f deg for %d; some hypothesis within 1 deg for %d"
        % (sum(r["lights"] is not None for r in rows_all), len(rows_all), OK_DEG, top_ok, any1),
        "causes: " + ", ".join("%s %d" % kv for kv in sorted(causes.items(), key=lambda kv: -kv[1])),
    ]
    open(os.path.join(out, "summary.txt"), "w").write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main(sys.argv[1])
