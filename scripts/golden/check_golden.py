#!/usr/bin/env python3
"""Independent 40-digit check of tests/golden/octave_golden.json (Octave's own accuracy).

Run from the repository root: python3 scripts/golden/check_golden.py
Needs only mpmath. Recomputes from the stored (double) matrices, in 40-digit arithmetic:
freqresp, sigma (SISO: |H|), minreal (= response of the original system), c2d zoh / tustin /
prewarp, feedback and lft (frequency by frequency), and the margins (crossings refined by
root finding on the exact loop). Prints the worst relative error of Octave per family and exits
non-zero if any exceeds a tenth of the test tolerance (1e-9 for responses, 1e-7 for margins),
so the golden data are known to be an order of magnitude better than what the C++ test demands.
balred and hsvd have no independent computation here.
"""

import json
import sys

import mpmath as mp

mp.mp.dps = 40
RESPONSE_LIMIT = 1e-9
MARGIN_LIMIT = 1e-7

data = json.load(open("tests/golden/octave_golden.json"))
systems = data["systems"]


def num(v):
    if isinstance(v, str):
        return {"Inf": mp.inf, "-Inf": -mp.inf, "NaN": mp.nan}[v]
    return mp.mpf(v)


def mat(rows, r, c):
    m = mp.zeros(r, c)
    for i in range(r):
        for j in range(c):
            m[i, j] = mp.mpf(rows[i][j])
    return m


def system(name):
    s = systems[name]
    nx, nu, ny = s["nx"], s["nu"], s["ny"]
    return (mat(s["A"], nx, nx), mat(s["B"], nx, nu), mat(s["C"], ny, nx), mat(s["D"], ny, nu), mp.mpf(s["Ts"]))


def point(w, ts):
    return mp.mpc(0, w) if ts == 0 else mp.exp(mp.mpc(0, w * ts))


def evaluate(model, p):
    a, b, c, d, _ = model
    if a.rows == 0:
        return d * mp.mpf(1)
    return c * mp.inverse(p * mp.eye(a.rows) - a) * b + d


def fro(m):
    return mp.sqrt(sum(abs(m[i, j]) ** 2 for i in range(m.rows) for j in range(m.cols)))


def golden_matrix(h, k):
    re, im = h["re"][k], h["im"][k]
    ny = len(re)
    nu = len(re[0]) if ny else 0
    m = mp.matrix(ny, nu)
    for i in range(ny):
        for j in range(nu):
            m[i, j] = mp.mpc(re[i][j], im[i][j])
    return m


def response_error(item, exact_at):
    worst = mp.mpf(0)
    for k, w in enumerate(item["w"]):
        ex = exact_at(mp.mpf(w))
        g = golden_matrix(item["H"], k)
        scale = fro(ex)
        worst = max(worst, fro(g - ex) / (scale if scale > 0 else 1))
    return worst


def zoh(model, ts):
    a, b, c, d, _ = model
    n, m = a.rows, b.cols
    big = mp.zeros(n + m, n + m)
    for i in range(n):
        for j in range(n):
            big[i, j] = a[i, j] * ts
        for j in range(m):
            big[i, n + j] = b[i, j] * ts
    e = mp.expm(big)
    return (e[0:n, 0:n], e[0:n, n:n + m], c, d, ts)


results = {}
failures = []


def record(family, name, err, limit):
    prev = results.get(family, (mp.mpf(0), ""))
    if err > prev[0]:
        results[family] = (err, name)
    if err > limit:
        failures.append(f"{family} {name}: {mp.nstr(err, 3)}")


for item in data["freqresp"]:
    model = system(item["system"])
    record("freqresp", item["system"], response_error(item, lambda w: evaluate(model, point(w, model[4]))), RESPONSE_LIMIT)

for item in data["sigma"]:
    model = system(item["system"])
    if model[1].cols != 1 or model[2].rows != 1:
        continue
    worst = mp.mpf(0)
    for k, w in enumerate(item["w"]):
        ex = abs(evaluate(model, point(mp.mpf(w), model[4]))[0, 0])
        worst = max(worst, abs(mp.mpf(item["sv"][k][0]) - ex) / ex)
    record("sigma (SISO)", item["system"], worst, RESPONSE_LIMIT)

for item in data["minreal"]:
    model = system(item["system"])
    record("minreal", item["system"], response_error(item, lambda w: evaluate(model, point(w, model[4]))), RESPONSE_LIMIT)

for item in data["c2d"]:
    model = system(item["system"])
    ts = mp.mpf(item["Ts"])
    label = f'{item["system"]} {item["method"]} Ts={item["Ts"]}'
    if item["method"] == "zoh":
        d = zoh(model, ts)
        err = response_error(item, lambda w: evaluate(d, point(w, ts)))
    else:
        w0 = mp.mpf(item["prewarp_rad_s"])
        beta = 2 / ts if w0 == 0 else w0 / mp.tan(w0 * ts / 2)

        def bilinear(w):
            z = point(w, ts)
            return evaluate(model, beta * (z - 1) / (z + 1))

        err = response_error(item, bilinear)
    record("c2d " + item["method"], label, err, RESPONSE_LIMIT)

for item in data["feedback"]:
    g, k = system(item["plant"]), system(item["controller"])
    ts = g[4]
    sign = item["sign"]

    def closed(w):
        p = point(w, ts)
        gw, kw = evaluate(g, p), evaluate(k, p)
        return mp.inverse(mp.eye(gw.rows) - sign * gw * kw) * gw

    record("feedback", f'{item["plant"]}/{item["controller"]}', response_error(item, closed), RESPONSE_LIMIT)

for item in data["lft"]:
    p_sys, k_sys = system(item["plant"]), system(item["controller"])
    ts = p_sys[4]
    nu2, ny2 = item["nu"], item["ny"]

    def lft(w):
        pt = point(w, ts)
        pw, kw = evaluate(p_sys, pt), evaluate(k_sys, pt)
        ny1, nu1 = pw.rows - ny2, pw.cols - nu2
        p11, p12 = pw[0:ny1, 0:nu1], pw[0:ny1, nu1:pw.cols]
        p21, p22 = pw[ny1:pw.rows, 0:nu1], pw[ny1:pw.rows, nu1:pw.cols]
        return p11 + p12 * kw * mp.inverse(mp.eye(ny2) - p22 * kw) * p21

    record("lft", f'{item["plant"]}/{item["controller"]}', response_error(item, lft), RESPONSE_LIMIT)

for item in data["margin"]:
    name = item["system"]
    model = system(name)
    ts = model[4]
    loop = lambda w: evaluate(model, point(w, ts))[0, 0]
    w_pc = mp.findroot(lambda w: mp.im(loop(w)), mp.mpf(item["w_gain"]))
    gm = 1 / abs(loop(w_pc))
    w_gc = mp.findroot(lambda w: abs(loop(w)) - 1, mp.mpf(item["w_phase"]))
    pm = 180 + mp.arg(loop(w_gc)) * 180 / mp.pi
    for label, golden, exact in (("GM", item["gain_margin"], gm), ("w_pc", item["w_gain"], w_pc),
                                 ("PM", item["phase_margin_deg"], pm), ("w_gc", item["w_phase"], w_gc)):
        record("margin", f"{name} {label}", abs(num(golden) - exact) / abs(exact), MARGIN_LIMIT)

for family, (err, name) in results.items():
    print(f"{family:16s} Octave worst relative error {mp.nstr(err, 3):>10s}  ({name})")
if failures:
    print("FAILED:\n  " + "\n  ".join(failures))
    sys.exit(1)
