## Demo data for scripts/run.sh: a 3x3 arm-like plant (outputs r, theta, h; DC gain = I; a
## resonance per axis whose frequency falls as the arm extends; r-h coupling) sampled at 1 kHz at
## three operating points, and a diagonal discrete PI controller that stabilises all three.
## Run from the repository root:  octave-cli --no-gui scripts/examples/make_demo.m
## Writes models/examples/demo_frf.json (fdtune.frf/1) and models/examples/demo_pid.json (fdtune.ss/1).
1;
pkg load control

function P = plant (r)
  s = tf ("s");
  wn = 80;                            # motor-loop bandwidth (rad/s)
  wp = 600 - 500 * (r - 0.15);        # resonance falls with extension r (m)
  wz = 0.8 * wp;
  base = wn^2 / (s^2 + 2*0.7*wn*s + wn^2);
  res = (wp^2 / wz^2) * (s^2 + 2*0.03*wz*s + wz^2) / (s^2 + 2*0.02*wp*s + wp^2);
  g = base * res;
  c = 0.15 * s / (s + 50) * base;     # r-h coupling, zero at DC
  P = [g, 0, c; 0, base * res * 1.0, 0; c, 0, g];
endfunction

function s = jmat (M)
  rowsv = cell (1, rows (M));
  for i = 1:rows (M)
    v = sprintf ("%.17g,", M(i, :));
    rowsv{i} = ["[", v(1:end-1), "]"];
  endfor
  s = ["[", strjoin(rowsv, ","), "]"];
endfunction

Ts = 1e-3;
w = logspace (0, log10 (pi / Ts), 400);
rs = [0.15, 0.35, 0.55];
names = {"r150_h0", "r350_h0", "r550_h0"};
ops = cell (1, 3);
for p = 1:3
  Pd = c2d (ss (plant (rs(p))), Ts, "zoh");
  H = freqresp (Pd, w);
  re = cell (1, numel (w));
  im = cell (1, numel (w));
  for k = 1:numel (w)
    re{k} = jmat (real (H(:, :, k)));
    im{k} = jmat (imag (H(:, :, k)));
  endfor
  ops{p} = sprintf ("{\"name\":\"%s\",\"scheduling\":{\"r\":%.17g,\"h\":0.3},\"response\":{\"re\":[%s],\"im\":[%s]}}", ...
                    names{p}, rs(p), strjoin (re, ","), strjoin (im, ","));
endfor
f = sprintf ("%.17g,", w);
txt = sprintf (["{\"schema\":\"fdtune.frf/1\",\"sample_time\":%.17g,\"frequency_unit\":\"rad/s\",", ...
                "\"frequencies\":[%s],\"inputs\":[\"u_r\",\"u_theta\",\"u_h\"],\"outputs\":[\"r\",\"theta\",\"h\"],", ...
                "\"operating_points\":[%s]}\n"], Ts, f(1:end-1), strjoin (ops, ","));
fid = fopen ("models/examples/demo_frf.json", "w"); fputs (fid, txt); fclose (fid);

## Diagonal PI, kp + ki/s per axis, discretised by Tustin.
s = tf ("s");
k1 = 0.4 + 25 / s;
K = c2d (ss (blkdiag (k1, k1, k1)), Ts, "tustin");
[a, b, c, d] = ssdata (K);
txt = sprintf ("{\"schema\":\"fdtune.ss/1\",\"sample_time\":%.17g,\"A\":%s,\"B\":%s,\"C\":%s,\"D\":%s}\n", ...
               Ts, jmat (a), jmat (b), jmat (c), jmat (d));
fid = fopen ("models/examples/demo_pid.json", "w"); fputs (fid, txt); fclose (fid);

for p = 1:3
  Pd = c2d (ss (plant (rs(p))), Ts, "zoh");
  L = Pd * K;
  cl = feedback (L, eye (3));
  [gm, pm, wg, wp] = margin (L(1, 1));
  printf ("%s: closed loop stable %d, L11 margins: GM %.2f dB, PM %.1f deg at %.1f rad/s\n", names{p}, ...
          isstable (cl), 20*log10 (gm), pm, wp);
endfor
