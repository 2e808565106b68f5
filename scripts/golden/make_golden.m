## Golden reference data from GNU Octave's control package for tests/engine/golden_octave_test.cpp.
##
## Run from the repository root:
##   octave-cli --no-gui scripts/golden/make_golden.m
## Writes tests/golden/octave_golden.json. Every system is deterministic (explicit matrices or
## fixed randn('state', seed)), so rerunning reproduces the file byte for byte.
##
## Layout of the JSON file (all numbers printed with %.17g, i.e. exact doubles):
##   systems.<name>  = {Ts, nx, nu, ny, A, B, C, D, note}; matrices as arrays of rows.
##   freqresp[]      = {system, w, H}   H = {re, im}, each nf arrays of ny rows of nu values.
##   sigma[]         = {system, w, sv}  sv = nf arrays of min(ny,nu) singular values (descending).
##   margin[]        = {system, gain_margin (absolute), phase_margin_deg, w_gain, w_phase}
##                     "Inf"/"NaN" strings stand for non-finite values.
##   minreal[]       = {system, order, expected_order, w, H}     response of minreal(sys)
##   hsvd[]          = {system, hsv}                             hsvd(sys) (stable part, offset 1e-8)
##   balred[]        = {system, order, stable_order, unstable_order, hsv, w, H}
##                     btamodred(sys, order, 'method', 'sr', 'alpha', -1e-8 | 1-1e-8, 'equil', false)
##   c2d[]           = {system, method ("zoh"|"tustin"|"prewarp"), Ts, prewarp_rad_s, w, H}
##   feedback[]      = {plant, controller, sign, w, H}           feedback(G, K, sign)
##   lft[]           = {plant, controller, nu, ny, w, H}         lft(P, K, nu, ny)

1;  # script file, not a function file

pkg load control

## ---------------------------------------------------------------- system construction helpers

## Modal realisation with the given real poles and complex pairs (rows [sigma, omega] give the block
## [sigma omega; -omega sigma]), hidden behind a well-conditioned similarity T = Q*diag(1..10^0.5).
function [A, B, C, D] = modal_ct (real_poles, pairs, nu, ny, seed, with_d)
  randn ("state", seed);
  n = numel (real_poles) + 2 * rows (pairs);
  A0 = zeros (n);
  idx = 1;
  for p = real_poles(:).'
    A0(idx, idx) = p;
    idx += 1;
  endfor
  for k = 1:rows (pairs)
    s = pairs(k, 1);
    w = pairs(k, 2);
    A0(idx:idx+1, idx:idx+1) = [s, w; -w, s];
    idx += 2;
  endfor
  [Q, ~] = qr (randn (n));
  T = Q * diag (logspace (0, 0.5, n));
  A = T * A0 / T;
  B = T * randn (n, nu);
  C = randn (ny, n) / T;
  D = with_d * randn (ny, nu);
endfunction

## Discrete modal realisation: real poles in (-1, 1] and pairs [r, theta] (z = r e^{±j theta}).
function [A, B, C, D] = modal_dt (real_poles, pairs, nu, ny, seed, with_d)
  rp = pairs;
  ct_pairs = [rp(:, 1) .* cos(rp(:, 2)), rp(:, 1) .* sin(rp(:, 2))];
  [A, B, C, D] = modal_ct (real_poles, ct_pairs, nu, ny, seed, with_d);
endfunction

function check_stable (sys, name)
  if (! isstable (sys))
    error ("make_golden: %s is not stable", name);
  endif
endfunction

## ---------------------------------------------------------------- JSON writer (full precision)

function s = jnum (x)
  if (isnan (x))
    s = '"NaN"';
  elseif (isinf (x))
    if (x > 0)
      s = '"Inf"';
    else
      s = '"-Inf"';
    endif
  else
    s = sprintf ("%.17g", x);
  endif
endfunction

function s = jvec (v)
  v = v(:).';
  if (isempty (v))
    s = "[]";
    return;
  endif
  if (any (! isfinite (v)))
    error ("make_golden: non-finite value in an array");
  endif
  s = ["[", sprintf("%.17g,", v)];
  s(end) = "]";
endfunction

function s = jmat (M)
  if (rows (M) == 0)
    s = "[]";
    return;
  endif
  parts = cell (1, rows (M));
  for i = 1:rows (M)
    parts{i} = jvec (M(i, :));
  endfor
  s = ["[", strjoin(parts, ","), "]"];
endfunction

function s = jresp (H)
  nf = size (H, 3);
  re = cell (1, nf);
  im = cell (1, nf);
  for k = 1:nf
    re{k} = jmat (real (H(:, :, k)));
    im{k} = jmat (imag (H(:, :, k)));
  endfor
  s = ["{\"re\":[", strjoin(re, ","), "],\"im\":[", strjoin(im, ","), "]}"];
endfunction

function s = jstr (t)
  s = ["\"", t, "\""];
endfunction

## ---------------------------------------------------------------- registry of systems

## `ts` overrides the sample time written for static gains, which Octave keeps sample-time free
## (tsam = -2) but fdtune needs to match the system they are connected to.
function reg = add_sys (reg, name, sys, note, ts = NaN)
  if (isfield (reg.sys, name))
    error ("make_golden: duplicate system %s", name);
  endif
  reg.sys.(name) = sys;
  reg.names{end+1} = name;
  reg.notes{end+1} = note;
  reg.ts{end+1} = ts;
endfunction

function w = grid_for (sys, nf)
  if (isct (sys))
    w = logspace (-2, 4, nf);
  else
    w = logspace (-2, log10 (0.999 * pi / sys.tsam), nf);
  endif
endfunction

function H = resp (sys, w)
  H = freqresp (sys, w);
  if (ndims (H) == 2 && numel (w) > 1)
    H = reshape (H, size (sys, 1), size (sys, 2), numel (w));
  endif
endfunction

function L = eval_at (sys, w)
  [a, b, c, d] = ssdata (sys);
  if (isct (sys))
    p = 1i * w;
  else
    p = exp (1i * w * sys.tsam);
  endif
  L = c * ((p * eye (rows (a)) - a) \ b) + d;
endfunction

reg.sys = struct ();
reg.names = {};
reg.notes = {};
reg.ts = {};
NF = 90;

## ---------------------------------------------------------------- continuous SISO
reg = add_sys (reg, "c1_lowpass", ss (-10, 4, 2.5, 0), "first-order low-pass 10/(s+10)");

[A, B, C, D] = modal_ct ([], [-2.5, 49.9374], 1, 1, 11, 0);
reg = add_sys (reg, "c2_resonance", ss (A, B, C, D), "lightly damped mode 50 rad/s, zeta 0.05");

[A, B, C, D] = modal_ct ([-1, -5, -20], [], 1, 1, 12, 0);
reg = add_sys (reg, "c3_real", ss (A, B, C, D), "three real poles, random zeros");

## Flexible joint: motor inertia J1, load J2, shaft stiffness k, damping c, motor friction b.
J1 = 0.01; J2 = 0.02; k = 100; c = 0.05; b = 0.002;
A = [0, 1, 0, 0;
     -k/J1, -(c+b)/J1, k/J1, c/J1;
     0, 0, 0, 1;
     k/J2, c/J2, -k/J2, -c/J2];
reg = add_sys (reg, "c4_flexible_joint", ss (A, [0; 1/J1; 0; 0], [0, 0, 1, 0], 0),
               "motor torque to load angle; integrator (rigid mode) plus resonance");

[A, B, C, D] = modal_ct ([0, -2], [-5, 30; -1, 4], 1, 1, 15, 0);
reg = add_sys (reg, "c5_integrator", ss (A, B, C, D), "integrator and two modes");

[A, B, C, D] = modal_ct ([-0.5, -400], [-3, 20; -10, 150], 1, 1, 16, 1);
reg = add_sys (reg, "c6_siso", ss (A, B, C, D), "order 6, feedthrough");

[A, B, C, D] = modal_ct ([], [-1, 5; -4, 40; -20, 300; -50, 1200], 1, 1, 18, 1);
reg = add_sys (reg, "c8_siso", ss (A, B, C, D), "order 8, four modes");

[A, B, C, D] = modal_ct ([-0.3, -2, -30, -800], [-0.8, 8; -3, 60; -15, 250; -60, 900], 1, 1, 112, 0);
reg = add_sys (reg, "c12_siso", ss (A, B, C, D), "order 12");

## ---------------------------------------------------------------- continuous 3x3
[A, B, C, D] = modal_ct ([-1, -7, -40], [], 3, 3, 33, 1);
reg = add_sys (reg, "m3_c", ss (A, B, C, D), "3x3 order 3, feedthrough");

## Three masses on springs: forces in, positions out.
m = [1, 0.5, 0.8]; kg = [20, 0, 5]; kc = [40, 30]; cdamp = 0.2;
K = diag (kg) + [kc(1), -kc(1), 0; -kc(1), kc(1)+kc(2), -kc(2); 0, -kc(2), kc(2)];
Cm = cdamp * [2, -1, 0; -1, 2, -1; 0, -1, 1];
Mi = diag (1 ./ m);
A = [zeros(3), eye(3); -Mi*K, -Mi*Cm];
reg = add_sys (reg, "m6_c_chain", ss (A, [zeros(3); Mi], [eye(3), zeros(3)], zeros (3)),
               "3-mass spring chain, forces to positions");

[A, B, C, D] = modal_ct ([-2, -50, -300], [-1, 10; -5, 80; -30, 400], 3, 3, 39, 0);
reg = add_sys (reg, "m9_c", ss (A, B, C, D), "3x3 order 9");

[A, B, C, D] = modal_ct ([], [-0.5, 3; -2, 20; -6, 70; -10, 200; -40, 500; -100, 1500], 3, 3, 312, 1);
reg = add_sys (reg, "m12_c", ss (A, B, C, D), "3x3 order 12, feedthrough");

## ---------------------------------------------------------------- discrete SISO
reg = add_sys (reg, "d1_lowpass", ss (0.99, 0.5, 0.02, 0, 1e-3), "first-order, Ts 1e-3");

[A, B, C, D] = modal_dt ([], [exp(-5e-3), 0.3], 1, 1, 21, 0);
reg = add_sys (reg, "d2_resonance", ss (A, B, C, D, 1e-3), "mode 300 rad/s, Ts 1e-3");

[A, B, C, D] = modal_dt ([0.999, 0.5], [0.98, 0.3], 1, 1, 23, 0);
A = blkdiag (A, 0.9);
B = [B; 0.3]; C = [C, -0.7];
reg = add_sys (reg, "d5_siso", ss (A, B, C, 0.1, 1e-3), "order 5, Ts 1e-3, feedthrough");

[A, B, C, D] = modal_dt ([0.995, -0.6], [0.999, 0.01; 0.99, 0.1; 0.95, 0.7; 0.9, 1.8], 1, 1, 210, 1);
reg = add_sys (reg, "d10_siso", ss (A, B, C, D, 1e-3), "order 10, Ts 1e-3");

[A, B, C, D] = modal_dt ([0.8], [0.9, 0.5], 1, 1, 213, 0);
reg = add_sys (reg, "d3_ts10ms", ss (A, B, C, D, 0.01), "order 3, Ts 0.01");

[A, B, C, D] = modal_dt ([1, 0.7], [0.85, 1.2], 1, 1, 214, 0);
reg = add_sys (reg, "d4_integrator", ss (A, B, C, D, 0.1), "order 4 with a pole at z = 1, Ts 0.1");

## ---------------------------------------------------------------- discrete 3x3
[A, B, C, D] = modal_dt ([0.99, 0.9], [0.97, 0.2], 3, 3, 34, 1);
reg = add_sys (reg, "dm4", ss (A, B, C, D, 1e-3), "3x3 order 4, Ts 1e-3");

[A, B, C, D] = modal_dt ([0.3, 0.95], [0.999, 0.02; 0.99, 0.5; 0.8, 2.5], 3, 3, 38, 1);
reg = add_sys (reg, "dm8", ss (A, B, C, D, 5e-4), "3x3 order 8, Ts 5e-4");

[A, B, C, D] = modal_dt ([0.5, -0.3], [0.95, 0.05; 0.9, 0.4; 0.85, 1.0; 0.8, 1.7; 0.7, 2.6], 3, 3, 312, 0);
reg = add_sys (reg, "dm12", ss (A, B, C, D, 0.01), "3x3 order 12, Ts 0.01");

[A, B, C, D] = modal_dt ([0.98, 0.6], [0.95, 0.9; 0.99, 0.15], 3, 3, 36, 0);
reg = add_sys (reg, "dm6", ss (A, B, C, D, 2e-3), "3x3 order 6, Ts 2e-3");

primary = reg.names;
for i = 1:numel (primary)
  s = reg.sys.(primary{i});
  if (! any (strcmp (primary{i}, {"c4_flexible_joint", "c5_integrator", "d4_integrator"})))
    check_stable (s, primary{i});
  endif
endfor

## ---------------------------------------------------------------- freqresp and sigma
freq_items = {};
sigma_items = {};
for i = 1:numel (primary)
  name = primary{i};
  s = reg.sys.(name);
  w = grid_for (s, NF);
  H = resp (s, w);
  sv = sigma (s, w);
  freq_items{end+1} = sprintf ("{\"system\":%s,\"w\":%s,\"H\":%s}", jstr (name), jvec (w), jresp (H));
  svparts = cell (1, numel (w));
  for kk = 1:numel (w)
    svparts{kk} = jvec (sv(:, kk));
  endfor
  sigma_items{end+1} = sprintf ("{\"system\":%s,\"w\":%s,\"sv\":[%s]}", jstr (name), jvec (w),
                                strjoin (svparts, ","));
endfor

## ---------------------------------------------------------------- margin (SISO loops)
margin_names = {};
function reg = add_loop (reg, name, L, note)
  reg = add_sys (reg, name, ss (L), note);
  cl = feedback (ss (L), 1);
  if (! isstable (cl))
    error ("make_golden: closed loop of %s is unstable", name);
  endif
endfunction

s = tf ("s");
reg = add_loop (reg, "L1_type1", 4 / (s * (s + 1) * (s + 2)), "4/(s(s+1)(s+2)), GM 1.5");
reg = add_loop (reg, "L2_third_order", 5 / (s + 1)^3, "5/(s+1)^3, GM 1.6");
reg = add_loop (reg, "L3_motor_lead", 20 * (0.3*s + 1) / (0.03*s + 1) / (s * (0.1*s + 1) * (0.005*s + 1)),
                "motor 1/(s(0.1s+1)(0.005s+1)) with lead 20(0.3s+1)/(0.03s+1)");
reg = add_loop (reg, "L4_pade", 2 * (1 - 0.05*s) / ((1 + 0.05*s) * (s + 1)), "first-order Pade delay");
reg = add_loop (reg, "L5_type2_lead", 8 * (s + 0.5) / (s^2 * (s + 5) * (s + 20)) * 10,
                "double integrator with lead and two lags");
reg = add_loop (reg, "L6_flex_pd", ss ((0.3*s + 1) / (0.03*s + 1)) * reg.sys.c4_flexible_joint,
                "flexible joint with lead controller");
P = c2d (ss (1 / (s * (s + 1))), 0.1, "zoh");
reg = add_loop (reg, "L7_d_type1_100ms", P, "zoh(1/(s(s+1))), Ts 0.1");
P = c2d (ss (1 / (s * (0.01*s + 1))), 1e-3, "zoh");
Kd = c2d (ss (50 * (0.02*s + 1) / (0.002*s + 1)), 1e-3, "tustin");
reg = add_loop (reg, "L8_d_motor_1ms", Kd * P, "zoh motor 1/(s(0.01s+1)) with tustin lead, Ts 1e-3");
reg = add_loop (reg, "L9_d_third_order", c2d (ss (5 / (s + 1)^3), 0.1, "zoh"), "zoh(5/(s+1)^3), Ts 0.1");
P = c2d (ss (1 / (s + 1)), 0.05, "zoh");
z = tf ("z", 0.05);
Kpi = ss (2 * (z - 0.9) / (z - 1));
reg = add_loop (reg, "L10_d_pi_50ms", Kpi * P, "PI 2(z-0.9)/(z-1) on zoh(1/(s+1)), Ts 0.05");

margin_items = {};
loop_names = {"L1_type1", "L2_third_order", "L3_motor_lead", "L4_pade", "L5_type2_lead", "L6_flex_pd", ...
              "L7_d_type1_100ms", "L8_d_motor_1ms", "L9_d_third_order", "L10_d_pi_50ms"};
for i = 1:numel (loop_names)
  name = loop_names{i};
  L = reg.sys.(name);
  [gm, pm, wg, wp] = margin (L);
  if (! (isfinite (wg) && isfinite (wp)))
    error ("make_golden: %s: margin found no crossing (w_gain %g, w_phase %g)", name, wg, wp);
  endif
  ## Independent check of Octave's crossings on the state-space model (the golden must be exact).
  if (isfinite (wg))
    Lg = eval_at (L, wg);
    if (abs (imag (Lg)) > 1e-9 * abs (Lg) || abs (1 / abs (Lg) - gm) > 1e-9 * gm)
      error ("make_golden: %s: margin gain crossover inaccurate (L = %g%+gi)", name, real (Lg), imag (Lg));
    endif
  endif
  if (isfinite (wp))
    Lp = eval_at (L, wp);
    if (abs (abs (Lp) - 1) > 1e-9 || abs (180 + angle (Lp) * 180 / pi - pm) > 1e-7)
      error ("make_golden: %s: margin phase crossover inaccurate (|L| = %.17g)", name, abs (Lp));
    endif
  endif
  margin_items{end+1} = sprintf ("{\"system\":%s,\"gain_margin\":%s,\"phase_margin_deg\":%s,\"w_gain\":%s,\"w_phase\":%s}",
                                 jstr (name), jnum (gm), jnum (pm), jnum (wg), jnum (wp));
endfor

## ---------------------------------------------------------------- minreal
## Hidden modes: x = [x_m; x_u; x_o] with x_u uncontrollable (not driven by u or x_m) and x_o
## unobservable (affects neither y nor x_m, x_u), mixed by an orthogonal transformation.
function sys = add_hidden (g, Au, Ao, seed)
  randn ("state", seed);
  [a, b, c, d] = ssdata (g);
  n = rows (a); nu_ = columns (b); ny_ = rows (c);
  nuc = rows (Au); nob = rows (Ao);
  A = [a, randn(n, nuc), zeros(n, nob);
       zeros(nuc, n), Au, zeros(nuc, nob);
       randn(nob, n), zeros(nob, nuc), Ao];
  B = [b; zeros(nuc, nu_); randn(nob, nu_)];
  C = [c, randn(ny_, nuc), zeros(ny_, nob)];
  [Q, ~] = qr (randn (n + nuc + nob));
  if (isct (g))
    sys = ss (Q * A * Q', Q * B, C * Q', d);
  else
    sys = ss (Q * A * Q', Q * B, C * Q', d, g.tsam);
  endif
endfunction

reg = add_sys (reg, "mr_c6_hidden", add_hidden (reg.sys.c6_siso, [-3, 1; -1, -3], -7, 41),
               "c6_siso with 2 uncontrollable and 1 unobservable modes");
reg = add_sys (reg, "mr_m6_hidden", add_hidden (reg.sys.m6_c_chain, -0.4, [-2, 0; 0, -9], 42),
               "m6_c_chain with 1 uncontrollable and 2 unobservable modes");
reg = add_sys (reg, "mr_d5_hidden", add_hidden (reg.sys.d5_siso, [0.6, 0.2; -0.2, 0.6], 0.45, 43),
               "d5_siso with 2 uncontrollable and 1 unobservable modes");
reg = add_sys (reg, "mr_dm4_hidden", add_hidden (reg.sys.dm4, 0.3, 0.7, 44),
               "dm4 with 1 uncontrollable and 1 unobservable mode");
G1 = ss (1 / (s + 2));
G2 = ss ((s + 2) / ((s + 5) * (s + 1)));
reg = add_sys (reg, "mr_cancel", G2 * G1, "(s+2)/((s+5)(s+1)) * 1/(s+2): pole-zero cancellation");
reg = add_sys (reg, "mr_static", ss ([-1, 0.5; 0, -2], zeros (2, 1), [1, 1], 2),
               "no controllable state: minimal realisation is the gain 2");

minreal_cases = {"mr_c6_hidden", 6; "mr_m6_hidden", 6; "mr_d5_hidden", 5; "mr_dm4_hidden", 4;
                 "mr_cancel", 2; "mr_static", 0};
minreal_items = {};
for i = 1:rows (minreal_cases)
  name = minreal_cases{i, 1};
  g = reg.sys.(name);
  r = minreal (g, 1e-9);
  order = rows (r.a);
  if (order != minreal_cases{i, 2})
    error ("make_golden: minreal(%s) has order %d, expected %d", name, order, minreal_cases{i, 2});
  endif
  w = grid_for (g, NF);
  minreal_items{end+1} = sprintf ("{\"system\":%s,\"tol\":1e-09,\"order\":%d,\"expected_order\":%d,\"w\":%s,\"H\":%s}",
                                  jstr (name), order, minreal_cases{i, 2}, jvec (w), jresp (resp (r, w)));
endfor

## ---------------------------------------------------------------- hsvd
hsvd_names = {"c1_lowpass", "c2_resonance", "c3_real", "c4_flexible_joint", "c5_integrator", "c6_siso", ...
              "c8_siso", "c12_siso", "m3_c", "m6_c_chain", "m9_c", "m12_c", "d1_lowpass", "d2_resonance", ...
              "d5_siso", "d10_siso", "d3_ts10ms", "d4_integrator", "dm4", "dm8", "dm12", "dm6"};
hsvd_items = {};
for i = 1:numel (hsvd_names)
  name = hsvd_names{i};
  hsv = hsvd (reg.sys.(name));
  hsvd_items{end+1} = sprintf ("{\"system\":%s,\"hsv\":%s}", jstr (name), jvec (hsv));
endfor

## ---------------------------------------------------------------- balanced truncation
## btamodred with 'method' 'sr' is square-root balanced truncation of the ALPHA-stable part; the
## unstable part (here: integrators) is kept. ALPHA = -1e-8 (continuous) / 1 - 1e-8 (discrete)
## matches fdtune's stable_decomposition margin. Orders are chosen at clear gaps of the HSVs.
balred_cases = {"c6_siso", 3; "c8_siso", 4; "c12_siso", 8; "c5_integrator", 3; "m9_c", 5; "m12_c", 8;
                "d10_siso", 7; "d4_integrator", 3; "dm8", 5; "dm12", 10};
balred_items = {};
for i = 1:rows (balred_cases)
  name = balred_cases{i, 1};
  nr = balred_cases{i, 2};
  g = reg.sys.(name);
  if (isct (g))
    alpha = -1e-8;
  else
    alpha = 1 - 1e-8;
  endif
  [gr, info] = btamodred (g, nr, "method", "sr", "alpha", alpha, "equil", false);
  if (rows (gr.a) != nr)
    error ("make_golden: btamodred(%s, %d) returned order %d", name, nr, rows (gr.a));
  endif
  nunst = rows (g.a) - info.ns;
  ns_kept = nr - nunst;
  if (ns_kept < numel (info.hsv) && info.hsv(ns_kept) < 1.5 * info.hsv(ns_kept + 1))
    error ("make_golden: %s: no HSV gap at the truncation order %d", name, nr);
  endif
  w = grid_for (g, NF);
  balred_items{end+1} = sprintf ("{\"system\":%s,\"order\":%d,\"stable_order\":%d,\"unstable_order\":%d,\"hsv\":%s,\"w\":%s,\"H\":%s}",
                                 jstr (name), nr, info.ns, nunst, jvec (info.hsv), jvec (w), jresp (resp (gr, w)));
endfor

## ---------------------------------------------------------------- c2d
c2d_cases = {"c1_lowpass", "zoh", 0.05, 0; "c2_resonance", "zoh", 1e-3, 0; "c4_flexible_joint", "zoh", 1e-3, 0;
             "c8_siso", "zoh", 1e-3, 0; "m6_c_chain", "zoh", 0.01, 0; "m12_c", "zoh", 1e-3, 0;
             "c2_resonance", "tustin", 1e-3, 0; "c3_real", "tustin", 0.01, 0; "c6_siso", "tustin", 1e-3, 0;
             "m9_c", "tustin", 1e-3, 0; "c5_integrator", "tustin", 0.01, 0;
             "c2_resonance", "prewarp", 0.01, 50; "c8_siso", "prewarp", 2e-3, 300; "m12_c", "prewarp", 1e-3, 500;
             "c12_siso", "prewarp", 1e-3, 900};
c2d_items = {};
for i = 1:rows (c2d_cases)
  name = c2d_cases{i, 1};
  method = c2d_cases{i, 2};
  ts = c2d_cases{i, 3};
  w0 = c2d_cases{i, 4};
  if (strcmp (method, "prewarp"))
    gd = c2d (reg.sys.(name), ts, "prewarp", w0);
  else
    gd = c2d (reg.sys.(name), ts, method);
  endif
  w = grid_for (gd, NF);
  c2d_items{end+1} = sprintf ("{\"system\":%s,\"method\":%s,\"Ts\":%s,\"prewarp_rad_s\":%s,\"w\":%s,\"H\":%s}",
                              jstr (name), jstr (method), jnum (ts), jnum (w0), jvec (w), jresp (resp (gd, w)));
endfor

## ---------------------------------------------------------------- feedback and lft
reg = add_sys (reg, "k_flex_lead", ss ((0.3*s + 1) / (0.03*s + 1)), "lead controller (0.3s+1)/(0.03s+1) for c4_flexible_joint");
reg = add_sys (reg, "k_gain_half", ss (0.5), "static gain 0.5");
## diag(k) (0.2s+1)/(0.02s+1) = diag(k) (10 - 450/(s+50))
kchain = diag ([30, 20, 25]);
reg = add_sys (reg, "k_chain_pd", ss (-50 * eye (3), eye (3), -450 * kchain, 10 * kchain),
               "diagonal lead controller diag(30,20,25)(0.2s+1)/(0.02s+1)");
zd = tf ("z", 1e-3);
reg = add_sys (reg, "k_d_pi", ss (0.02 * (zd - 0.99) / (zd - 0.999)), "discrete lag controller, Ts 1e-3");
reg = add_sys (reg, "k_dm_gain", ss (zeros (0), zeros (0, 3), zeros (3, 0), [0.02, 0.005, 0; -0.003, 0.01, 0.002; 0.001, 0, 0.015], 1e-3), "3x3 static gain, Ts 1e-3", 1e-3);
reg = add_sys (reg, "k_c_lowpass", ss (1 / (s + 10)), "1/(s+10)");

feedback_cases = {"c4_flexible_joint", "k_flex_lead", -1; "c2_resonance", "k_gain_half", -1;
                  "m6_c_chain", "k_chain_pd", -1; "d5_siso", "k_d_pi", -1; "dm4", "k_dm_gain", +1;
                  "c3_real", "k_c_lowpass", +1; "m3_c", "m3_c", -1};
feedback_items = {};
for i = 1:rows (feedback_cases)
  g = reg.sys.(feedback_cases{i, 1});
  kk = reg.sys.(feedback_cases{i, 2});
  sgn = feedback_cases{i, 3};
  cl = feedback (g, kk, sgn);
  if (! isstable (cl))
    error ("make_golden: feedback(%s, %s) is unstable", feedback_cases{i, 1}, feedback_cases{i, 2});
  endif
  w = grid_for (cl, NF);
  feedback_items{end+1} = sprintf ("{\"plant\":%s,\"controller\":%s,\"sign\":%d,\"w\":%s,\"H\":%s}",
                                   jstr (feedback_cases{i, 1}), jstr (feedback_cases{i, 2}), sgn, jvec (w),
                                   jresp (resp (cl, w)));
endfor

## Generalised plants: exogenous inputs first, control inputs last; performance outputs first,
## measured outputs last (lft(P, K, nu, ny): nu = K outputs, ny = K inputs).
[A, B, C, D] = modal_ct ([-1, -30], [-4, 25; -0.5, 6], 3, 3, 51, 0);
reg = add_sys (reg, "p_c_3x3", ss (A, B, C, D), "generalised plant 3x3, 2 exogenous + 1 control");
reg = add_sys (reg, "k_c_siso2", ss (0.3 * (s + 2) / ((s + 4) * (0.05*s + 1))), "order-2 controller");
[A, B, C, D] = modal_ct ([-3, -60, -0.7], [-2, 15; -8, 90; -20, 300], 6, 6, 52, 1);
D(4:6, 4:6) = 0.1 * D(4:6, 4:6);
reg = add_sys (reg, "p_c_6x6", ss (A, B, C, D), "generalised plant 6x6, 3 exogenous + 3 control, P22 with feedthrough");
[A, B, C, D] = modal_ct ([-5, -1, -12], [], 3, 3, 53, 0);
reg = add_sys (reg, "k_c_3x3", ss (0.2 * A, 0.3 * B, 0.2 * C, 0.05 * eye (3)), "3x3 controller order 3");
[A, B, C, D] = modal_dt ([0.9, 0.995], [0.97, 0.3], 3, 4, 54, 1);
reg = add_sys (reg, "p_d_4x3", ss (A, B, C, D, 1e-3), "discrete plant 4x3: 2 exogenous + 1 control, 2 measured");
reg = add_sys (reg, "k_d_1x2", ss (0.5, [0.03, -0.06], 0.3, [0.015, 0.03], 1e-3), "discrete controller 2 in, 1 out");
[A, B, C, D] = modal_ct ([-2, -9], [-1, 7], 2, 2, 55, 1);
reg = add_sys (reg, "p_c_2x2_d", ss (A, B, C, D), "2x2 plant with full feedthrough");
reg = add_sys (reg, "k_static_03", ss (0.3), "static gain 0.3");

lft_cases = {"p_c_3x3", "k_c_siso2", 1, 1; "p_c_6x6", "k_c_3x3", 3, 3; "p_d_4x3", "k_d_1x2", 1, 2;
             "p_c_2x2_d", "k_static_03", 1, 1};
lft_items = {};
for i = 1:rows (lft_cases)
  p = reg.sys.(lft_cases{i, 1});
  kk = reg.sys.(lft_cases{i, 2});
  cl = lft (p, kk, lft_cases{i, 3}, lft_cases{i, 4});
  if (! isstable (cl))
    error ("make_golden: lft(%s, %s) is unstable", lft_cases{i, 1}, lft_cases{i, 2});
  endif
  w = grid_for (cl, NF);
  lft_items{end+1} = sprintf ("{\"plant\":%s,\"controller\":%s,\"nu\":%d,\"ny\":%d,\"w\":%s,\"H\":%s}",
                              jstr (lft_cases{i, 1}), jstr (lft_cases{i, 2}), lft_cases{i, 3}, lft_cases{i, 4},
                              jvec (w), jresp (resp (cl, w)));
endfor

## ---------------------------------------------------------------- write
sys_items = cell (1, numel (reg.names));
for i = 1:numel (reg.names)
  name = reg.names{i};
  g = reg.sys.(name);
  [a, b, c, d] = ssdata (g);
  if (! isnan (reg.ts{i}))
    ts = reg.ts{i};
  elseif (isct (g))
    ts = 0;
  else
    ts = g.tsam;
  endif
  sys_items{i} = sprintf ("%s:{\"Ts\":%s,\"nx\":%d,\"nu\":%d,\"ny\":%d,\"A\":%s,\"B\":%s,\"C\":%s,\"D\":%s,\"note\":%s}",
                          jstr (name), jnum (ts), rows (a), columns (d), rows (d), jmat (a), jmat (b), jmat (c),
                          jmat (d), jstr (reg.notes{i}));
endfor

cv = ver ("control");
sep = sprintf (",\n");
out = ["{\n", ...
       "\"schema\":\"fdtune.golden.octave/1\",\n", ...
       "\"generator\":\"scripts/golden/make_golden.m\",\n", ...
       "\"octave_version\":", jstr(version()), ",\n", ...
       "\"control_version\":", jstr(cv.Version), ",\n", ...
       "\"systems\":{\n", strjoin(sys_items, sep), "},\n", ...
       "\"freqresp\":[\n", strjoin(freq_items, sep), "],\n", ...
       "\"sigma\":[\n", strjoin(sigma_items, sep), "],\n", ...
       "\"margin\":[\n", strjoin(margin_items, sep), "],\n", ...
       "\"minreal\":[\n", strjoin(minreal_items, sep), "],\n", ...
       "\"hsvd\":[\n", strjoin(hsvd_items, sep), "],\n", ...
       "\"balred\":[\n", strjoin(balred_items, sep), "],\n", ...
       "\"c2d\":[\n", strjoin(c2d_items, sep), "],\n", ...
       "\"feedback\":[\n", strjoin(feedback_items, sep), "],\n", ...
       "\"lft\":[\n", strjoin(lft_items, sep), "]\n", ...
       "}\n"];

fid = fopen ("tests/golden/octave_golden.json", "w");
if (fid < 0)
  error ("make_golden: cannot open tests/golden/octave_golden.json (run from the repository root)");
endif
fputs (fid, out);
fclose (fid);
printf ("make_golden: %d systems, %d responses written to tests/golden/octave_golden.json\n",
        numel (reg.names), numel (freq_items));
