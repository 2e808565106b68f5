## Reference optima of Octave's hinfsyn (control package, SLICOT SB10DD) for
## tests/synthesis/channels_test.cpp: discrete generalized plants P = [P11 P12; P21 P22]
## (z and w first, then y and u), built from stable plants and stable weights in continuous time
## and discretised by ZOH. fdtune's minimum gamma from the FRF of each plant must not fall below
## these optima (a lower value would be a false certificate) and should come within 5 %.
##
## Run from the repository root:
##   octave-cli --no-gui scripts/golden/make_hinfsyn_refs.m
## Writes tests/golden/hinfsyn_refs.json (numbers printed with %.17g):
##   plants[] = {name, Ts, nz, nw, ny, nu, A, B, C, D, gamma, closed_loop_hinf, controller_order}
##   gamma: hinfsyn's optimum (gamma iteration to TOLGAM = 1e-10); closed_loop_hinf: norm(lft(P, K), inf)
##   of its controller; matrices as arrays of rows.

1;  # script file

pkg load control

function s = num (x)
  if (isinf (x))
    s = "\"inf\"";
  else
    s = sprintf ("%.17g", x);
  endif
endfunction

function s = mat (M)
  rows_ = {};
  for i = 1:rows (M)
    vals = arrayfun (@num, M(i, :), "UniformOutput", false);
    rows_{end+1} = ["[", strjoin(vals, ", "), "]"];
  endfor
  s = ["[", strjoin(rows_, ", "), "]"];
endfunction

## Generalized plant of a mixed-sensitivity problem with outputs [W1 e; W2 u; (W3 y)], e = d - G u
## (+ noise gain * n on the measurement when noise > 0), w = [d; (n)], y_meas = e (+ noise).
function P = mixed(G, W1, W2, W3, noise)
  ny = rows (G);
  nu = columns (G);
  I = eye (ny);
  z1 = [W1, -W1 * G];
  z2 = [zeros(rows (W2), ny), W2];
  zs = [z1; z2];
  if (! isempty (W3))
    zs = [zs; [zeros(rows (W3), ny), W3 * G]];
  endif
  meas = [I, -G];
  if (noise > 0)
    nz = rows (zs);
    zs = [zs(:, 1:ny), zeros(nz, ny), zs(:, ny+1:end)];
    meas = [I, noise * I, -G];
  endif
  P = minreal (ss ([zs; meas]), 1e-10);
endfunction

Ts = 0.01;
s = tf ("s");
cases = {};

## SISO: first-order lag with a second pole; low-frequency emphasis on S, control effort at high frequency.
G1 = 10 / ((s + 1) * (s / 20 + 1));
W1 = 0.5 * (s / 10 + 1) / (s / 0.1 + 1);
W2 = 0.1 * (s + 1) / (s / 100 + 1);
cases(end+1, :) = {"siso_lag", mixed(G1, W1, W2, [], 0), 1, 1};

## SISO: a lightly damped resonance.
G2 = 1 / ((s / 5)^2 + 0.1 * s / 5 + 1);
W1b = 0.4 * (s / 5 + 1) / (s / 0.05 + 1);
W2b = 0.2 * (s / 2 + 1) / (s / 200 + 1);
cases(end+1, :) = {"siso_resonance", mixed(G2, W1b, W2b, [], 0), 1, 1};

## SISO with measurement noise (nw = 2: P11 does not factor through P21).
cases(end+1, :) = {"siso_noise", mixed(G1, W1, W2, [], 0.3), 1, 1};

## SISO S / KS / T.
W3 = 0.5 * (s / 2 + 1) / (s / 200 + 1);
cases(end+1, :) = {"siso_s_ks_t", mixed(G2, W1b, W2b, W3, 0), 1, 1};

## 2x2 coupled plant.
G5 = [1 / (s + 1), 0.5 / (s + 2); 0.2 / (s + 3), 2 / (s + 1)];
W15 = 0.5 * (s / 10 + 1) / (s / 0.1 + 1) * eye(2);
W25 = 0.1 * (s + 1) / (s / 100 + 1) * eye(2);
cases(end+1, :) = {"mimo_coupled", mixed(G5, W15, W25, [], 0), 2, 2};

## 2x2 with measurement noise (nw = 4).
cases(end+1, :) = {"mimo_noise", mixed(G5, W15, W25, [], 0.3), 2, 2};

## 2x2 with a resonance in one channel.
G7 = [G2, 0.3 / (s + 2); 0.1 / (s + 1), 3 / (s + 3)];
cases(end+1, :) = {"mimo_resonance", mixed(G7, 0.4 * (s / 5 + 1) / (s / 0.05 + 1) * eye(2), W25, [], 0), 2, 2};

out = {};
for k = 1:rows (cases)
  [name, Pc, ny, nu] = cases{k, :};
  Pd = c2d (Pc, Ts, "zoh");
  [K, N, gamma] = hinfsyn (Pd, ny, nu, "method", "optimal", "tolgam", 1e-10);
  [A, B, C, D] = ssdata (Pd);
  nz = rows (D) - ny;
  nw = columns (D) - nu;
  cl = norm (N, inf);
  if (max (abs (eig (N))) >= 1)
    error ("%s: hinfsyn's closed loop is unstable", name);
  endif
  printf ("%-16s nx %d, nz %d, nw %d: gamma %.10g, ||lft(P, K)||inf %.10g, K order %d\n", name, rows (A), nz, nw, gamma, cl, rows (K.a));
  out{end+1} = sprintf (["{\"name\": \"%s\", \"Ts\": %s, \"nz\": %d, \"nw\": %d, \"ny\": %d, \"nu\": %d, \"A\": %s, \"B\": %s, \"C\": %s, ", ...
                         "\"D\": %s, \"gamma\": %s, \"closed_loop_hinf\": %s, \"controller_order\": %d}"], ...
                        name, num (Ts), nz, nw, ny, nu, mat (A), mat (B), mat (C), mat (D), num (gamma), num (cl), rows (K.a));
endfor

fid = fopen ("tests/golden/hinfsyn_refs.json", "w");
fprintf (fid, "{\"source\": \"scripts/golden/make_hinfsyn_refs.m (Octave %s, control %s)\",\n \"plants\": [\n  %s\n]}\n", ...
         version (), pkg ("describe", "control"){1}.version, strjoin (out, ",\n  "));
fclose (fid);
