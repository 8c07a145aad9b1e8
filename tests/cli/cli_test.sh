#!/usr/bin/env bash
# End-to-end checks of the lensqc command line on the bundled samples. Prints one line per check
# and "N passed, M failed" at the end; exits non-zero on any failure.
set -u
. "$(dirname "$0")/test_lib.sh" "$@"

expect 0 "lensqc --help" -- "$lensqc" --help
for c in check batch watch register curvature info tessellate make-sample; do
  expect 0 "lensqc $c --help" -- "$lensqc" "$c" --help
  grep -q "usage: lensqc $c" "$tmp/out" && ok "$c help text" || bad "$c help text"
done
# The lens-power options (issue 29) are offered and their rule between fields is one line.
"$lensqc" check --help > "$tmp/check-help" 2>&1
for f in --front-radius-mm --centre-thickness-mm --rx; do
  grep -q -- "$f" "$tmp/check-help" && ok "check --help offers $f" || bad "check --help lacks $f"
done
expect 2 "front radius without a thickness" -- "$lensqc" check --quiet --design "$src/samples/pal/design.step" --measured "$src/samples/pal/measured.xyz" --front-radius-mm 88 --out "$tmp/lp0"
one_line_error "front radius without a thickness"
grep -q -- "--centre-thickness-mm" "$tmp/err" && ok "the missing thickness named" || bad "the missing thickness not named"
expect 2 "no command" -- "$lensqc"
expect 2 "unknown command" -- "$lensqc" frobnicate
one_line_error "unknown command"
expect 2 "unknown option" -- "$lensqc" check --design x --bogus
one_line_error "unknown option"
grep -q -- "--bogus" "$tmp/err" && ok "unknown option named" || bad "unknown option not named"
expect 2 "missing design file" -- "$lensqc" check --design "$tmp/none.step" --measured "$src/samples/pal/measured.xyz" --out "$tmp/c0"
one_line_error "missing design file"
grep -q "none.step" "$tmp/err" && ok "missing file named" || bad "missing file not named"
[ ! -e "$tmp/c0/report.png" ] && ok "no report for an uncheckable lens" || bad "report written for an uncheckable lens"
grep -q '"verdict": "error"' "$tmp/c0/result.json" && ok "result.json says error" || bad "result.json lacks the error"
printf '1 2 3\n4 five 6\n' > "$tmp/bad.xyz"
expect 2 "bad measurement field" -- "$lensqc" check --design "$src/samples/pal/design.step" --measured "$tmp/bad.xyz" --out "$tmp/c1"
grep -q "bad.xyz:2" "$tmp/c1/result.json" && ok "bad field's line named" || bad "bad field's line not named"
expect 2 "directory as design" -- "$lensqc" info "$tmp"
one_line_error "directory as design"
expect 2 "bad number" -- "$lensqc" check --design a --measured b --out c --probe-radius abc
one_line_error "bad number"

# The main job on the samples: pass, fail at a tight tolerance.
expect 0 "check pal passes" -- "$lensqc" check --quiet --design "$src/samples/pal/design.step" --measured "$src/samples/pal/measured.xyz" --probe-radius 1 --index 1.53 --out "$tmp/pal"
for f in report.png report.pdf result.json deviations.csv; do
  [ -s "$tmp/pal/$f" ] && ok "check wrote $f" || bad "check did not write $f"
done
expect 1 "check pal fails a 1 um PV tolerance" -- "$lensqc" check --quiet --design "$src/samples/pal/design.step" --measured "$src/samples/pal/measured.xyz" --probe-radius 1 --index 1.53 --pv-um 1 --out "$tmp/pal-tight"
grep -q '"verdict": "fail"' "$tmp/pal-tight/result.json" && ok "fail recorded" || bad "fail not recorded"
# The console's reason in the report header's words (issue 33.5), not result.json's keys.
grep -q '^  PV [0-9.]* µm over 1 µm, beyond the guard band (U [0-9.]* µm): fail$' "$tmp/out" &&
  ok "the console names the criterion with its unit" || bad "console reason: $(sed -n 2p "$tmp/out")"
grep -q 'pv_um\|exceeds its limit' "$tmp/out" && bad "snake_case reason on the console" ||
  ok "no snake_case reason on the console"
# The tessellation cache: the default folder is filled with the levels the check ran (on pal the
# finest alone: the guess's pose is closer than the coarse levels' chords); a corrupt file there
# is ignored (warning), rewritten, and the figures are the same; --no-cache and --cache-dir are
# obeyed.
tess="$XDG_CACHE_HOME/lensqc/tessellations"
[ "$(ls "$tess"/*.tess 2>/dev/null | wc -l)" = 1 ] && ok "check filled the default cache (the level it ran)" || bad "default cache not filled: $(ls "$tess" 2>&1)"
[ "$(ls "$tess"/design-*.step.brep 2>/dev/null | wc -l)" = 1 ] && ok "check kept the translated design" || bad "no design in the cache: $(ls "$tess" 2>&1)"
for f in "$tess"/*.tess; do printf 'corrupt' > "$f"; done
expect 0 "check pal with a corrupt cache" -- "$lensqc" check --design "$src/samples/pal/design.step" --measured "$src/samples/pal/measured.xyz" --probe-radius 1 --index 1.53 --out "$tmp/pal-corrupt"
grep -q "tessellation cache: .* ignored" "$tmp/err" && ok "corrupt cache file named in a warning" || bad "no warning for a corrupt cache file"
same_figures() { python3 -c "import json,sys; a,b=(json.load(open(p)) for p in sys.argv[1:]); k=('rms_um','pv_um'); sys.exit(0 if [a['deviation'][x] for x in k]==[b['deviation'][x] for x in k] else 1)" "$1" "$2"; }
same_figures "$tmp/pal/result.json" "$tmp/pal-corrupt/result.json" && ok "same figures with a corrupt cache" || bad "figures differ with a corrupt cache"
[ "$(head -c 20 "$(ls "$tess"/*.tess | head -1)")" = "LENSQC-TESSELLATION" ] && ok "corrupt cache file rewritten" || bad "corrupt cache file not rewritten"
expect 0 "check pal --no-cache" -- "$lensqc" check --quiet --no-cache --design "$src/samples/pal/design.step" --measured "$src/samples/pal/measured.xyz" --probe-radius 1 --index 1.53 --out "$tmp/pal-nocache" --cache-dir "$tmp/unused-cache"
[ ! -e "$tmp/unused-cache" ] && ok "--no-cache writes no cache" || bad "--no-cache wrote a cache"
expect 0 "check pal --cache-dir" -- "$lensqc" check --quiet --cache-dir "$tmp/own-cache" --design "$src/samples/pal/design.step" --measured "$src/samples/pal/measured.xyz" --probe-radius 1 --index 1.53 --out "$tmp/pal-owncache"
[ "$(ls "$tmp/own-cache"/*.tess 2>/dev/null | wc -l)" = 1 ] && ok "--cache-dir filled" || bad "--cache-dir not filled"
same_figures "$tmp/pal/result.json" "$tmp/pal-owncache/result.json" && ok "same figures from --cache-dir" || bad "figures differ from --cache-dir"
expect 0 "check from IGES" -- "$lensqc" check --quiet --design "$src/samples/toric/design.iges" --measured "$src/samples/toric/measured.xyz" --probe-radius 1 --index 1.53 --out "$tmp/toric"

expect 0 "curvature maps" -- "$lensqc" curvature --quiet --design "$src/samples/sphere/design.step" --measured "$src/samples/sphere/measured.xyz" --probe-radius-mm 1 --refractive-index 1.53 --out "$tmp/curv"
for f in mean_sphere.png cylinder.png gauss.png design_power.csv measured_power.csv; do
  [ -s "$tmp/curv/$f" ] && ok "curvature wrote $f" || bad "curvature did not write $f"
done
grep -q "^measured registered to the design: residual RMS" "$tmp/out" && ok "curvature registered the measurement" || bad "curvature did not register: $(cat "$tmp/out")"
grep -q "^mean sphere map: colour scale .*; measured [0-9]* of 2821 values beyond it" "$tmp/out" && ok "curvature says what its scale clips" || bad "no clipping line: $(cat "$tmp/out")"
expect 0 "curvature --no-register" -- "$lensqc" curvature --quiet --no-register --map mean --design "$src/samples/sphere/design.step" --measured "$src/samples/sphere/measured.xyz" --probe-radius 1 --index 1.53 --out "$tmp/curv-machine"
grep -q "registered" "$tmp/out" && bad "--no-register registered" || ok "--no-register keeps the machine frame"
# auto (the default): the registration's log says the values came from the point file's comment,
# not "the option" (curvature resolved them before handing them on).
expect 0 "curvature with the file's settings" -- "$lensqc" curvature --map mean --design "$src/samples/sphere/design.step" --measured "$src/samples/sphere/measured.xyz" --refractive-index 1.6 --out "$tmp/curv-auto"
grep -q "probe radius 1 mm (from measured.xyz's probe_radius_mm comment), refractive index 1.6 (from the option)" "$tmp/err" && ok "curvature says where its radius and index came from" || bad "curvature sources: $(grep 'probe radius' "$tmp/err")"
expect 2 "curvature --probe-radius -1" -- "$lensqc" curvature --quiet --measured "$src/samples/sphere/measured.xyz" --probe-radius -1 --out "$tmp/curv-neg"
grep -q "option --probe-radius must not be negative" "$tmp/err" && ok "curvature names the option as typed" || bad "curvature --probe-radius -1: $(cat "$tmp/err")"
expect 2 "curvature --map-px 10" -- "$lensqc" curvature --quiet --map-px 10 --design "$src/samples/sphere/design.step" --out "$tmp/curv-small"
grep -q "300 to 2000 px" "$tmp/err" && ok "--map-px range named" || bad "--map-px: $(cat "$tmp/err")"
expect 0 "info" -- "$lensqc" info "$src/samples/pal/design.iges"
grep -q "chosen: face 0" "$tmp/out" && ok "info names the face" || bad "info does not name the face"
expect 0 "tessellate" -- "$lensqc" tessellate --design "$src/samples/sphere/design.step" --chord-mm 0.1,0.01 --out "$tmp/lod"
[ -s "$tmp/lod/lod_0.01mm.ply" ] && ok "tessellate wrote a level" || bad "tessellate wrote no level"
# The depth-buffer images drawn through EGL give the CPU rasteriser's figures; where no EGL
# driver can be loaded the check falls back to the CPU with a warning, and still passes.
expect 0 "check pal --depth-rendering egl" -- "$lensqc" check --quiet --depth-rendering egl --design "$src/samples/pal/design.step" --measured "$src/samples/pal/measured.xyz" --probe-radius 1 --index 1.53 --out "$tmp/pal-egl"
# (the final fit refits every point from the stage's pose: the same figures to rounding)
close_figures() { python3 -c "import json,sys; a,b=(json.load(open(p)) for p in sys.argv[1:]); sys.exit(0 if all(abs(a['deviation'][x]-b['deviation'][x])<=1e-9*abs(a['deviation'][x]) for x in ('rms_um','pv_um')) else 1)" "$1" "$2"; }
close_figures "$tmp/pal/result.json" "$tmp/pal-egl/result.json" && ok "the same figures drawn through EGL" || bad "figures differ through EGL"
expect 0 "check pal --depth-rendering egl without a driver" -- env __EGL_VENDOR_LIBRARY_FILENAMES=/nonexistent.json "$lensqc" check --quiet --depth-rendering egl --design "$src/samples/pal/design.step" --measured "$src/samples/pal/measured.xyz" --probe-radius 1 --index 1.53 --out "$tmp/pal-noegl"
grep -q "no EGL renderer: the depth-buffer images were drawn on the CPU" "$tmp/err" && ok "the fallback to the CPU is a warning" || bad "no fallback warning: $(cat "$tmp/err")"
grep -q '"depth buffer"' "$tmp/pal-noegl/result.json" && ok "the depth-buffer stage ran on the CPU" || bad "the depth-buffer stage did not run"
same_figures "$tmp/pal/result.json" "$tmp/pal-noegl/result.json" && ok "same figures after the fallback" || bad "figures differ after the fallback"
expect 2 "check --depth-rendering gpu" -- "$lensqc" check --quiet --depth-rendering gpu --design "$src/samples/pal/design.step" --measured "$src/samples/pal/measured.xyz" --out "$tmp/pal-gpu"
one_line_error "check --depth-rendering gpu"
# The STEP and IGES translators are a module each, loaded on the first translation of its format:
# without it a STEP design cannot be read (one line naming the design and the module), but one
# from the design cache can.
expect 2 "check without the translator module" -- env LENSQC_EXCHANGE_DIR=/nonexistent "$lensqc" check --quiet --no-cache --design "$src/samples/pal/design.step" --measured "$src/samples/pal/measured.xyz" --out "$tmp/pal-nomodule"
one_line_error "check without the translator module"
grep -q "design.step: cannot load lensqc's STEP translator module (/nonexistent/liblensqc_exchange_step.so: no such file)" "$tmp/err" && ok "the missing module is named with the design" || bad "missing module: $(cat "$tmp/err")"
# Found from where the program is, never from a path fixed at build time: a build tree moved
# elsewhere uses its own module; a lone copy of the program finds none and says so.
module="$(dirname "$lensqc")/../../nurbs/liblensqc_exchange_step.so"
mkdir -p "$tmp/moved/src/cli" "$tmp/moved/nurbs" "$tmp/lone"
cp "$lensqc" "$tmp/moved/src/cli/lensqc" && cp "$module" "$tmp/moved/nurbs/" && touch "$tmp/moved/CMakeCache.txt" && cp "$lensqc" "$tmp/lone/lensqc"
expect 0 "a moved build tree reads STEP with its own module" -- "$tmp/moved/src/cli/lensqc" info "$src/samples/pal/design.step"
expect 2 "a lone copy of the program finds no module" -- "$tmp/lone/lensqc" info "$src/samples/pal/design.step"
one_line_error "a lone copy of the program finds no module"
# One module a format: reading a STEP design loads the STEP translator's libraries and not the
# IGES translator's (TKIGES with TKBool, TKBO and TKPrim: 40 % of the relocations), and the other
# way round.
step_inits=$(LD_DEBUG=libs "$lensqc" info "$src/samples/pal/design.step" 2>&1 >/dev/null | grep -c "calling init:.*/libTK\(IGES\|STEP\)\.so" || true)
step_iges=$(LD_DEBUG=libs "$lensqc" info "$src/samples/pal/design.step" 2>&1 >/dev/null | grep -c "calling init:.*/libTKIGES\.so" || true)
iges_step=$(LD_DEBUG=libs "$lensqc" info "$src/samples/pal/design.iges" 2>&1 >/dev/null | grep -c "calling init:.*/libTKSTEP\.so" || true)
[ "$step_inits" = 1 ] && [ "$step_iges" = 0 ] && [ "$iges_step" = 0 ] && ok "a STEP read loads the STEP translator only, an IGES read the IGES one only" || bad "translator libraries loaded: STEP read $step_inits (IGES among them: $step_iges), IGES read loaded TKSTEP: $iges_step"
expect 0 "check from the design cache without the translator module" -- env LENSQC_EXCHANGE_DIR=/nonexistent "$lensqc" check --quiet --design "$src/samples/pal/design.step" --measured "$src/samples/pal/measured.xyz" --probe-radius 1 --index 1.53 --out "$tmp/pal-cached"
expect 0 "make-sample" -- "$lensqc" make-sample --quiet --kind toric --seed 3 --out "$tmp/ms"
for f in design.step design.iges measured.xyz truth.json; do
  [ -s "$tmp/ms/$f" ] && ok "make-sample wrote $f" || bad "make-sample did not write $f"
done
# The check's option names (old names kept), and errors that name the option, not a spec field.
ms_pal="--quiet --kind progressive --blank-mm 30 --aperture-mm 20 --grid-mm 1 --no-iges"
expect 0 "make-sample --refractive-index --probe-radius-mm" -- "$lensqc" make-sample $ms_pal --refractive-index 1.6 --probe-radius-mm 0.5 --out "$tmp/ms-new"
grep -q "^# aperture_mm=20 probe_radius_mm=0.5 refractive_index=1.6$" "$tmp/ms-new/measured.xyz" && ok "make-sample's settings line has the given values" || bad "make-sample settings: $(head -3 "$tmp/ms-new/measured.xyz")"
expect 0 "make-sample --index --probe-radius (old names)" -- "$lensqc" make-sample $ms_pal --index 1.6 --probe-radius 0.5 --out "$tmp/ms-old"
cmp -s "$tmp/ms-new/measured.xyz" "$tmp/ms-old/measured.xyz" && ok "old names do what the new ones do" || bad "old and new names differ"
expect 2 "make-sample --add-dpt 5" -- "$lensqc" make-sample --quiet --kind progressive --add-dpt 5 --out "$tmp/ms-add"
one_line_error "make-sample --add-dpt 5"
grep -q "error: option --add-dpt must be in \[1, 3\] D, got 5$" "$tmp/err" && ok "the add's range names --add-dpt" || bad "--add-dpt 5: $(cat "$tmp/err")"
[ ! -e "$tmp/ms-add" ] && ok "nothing written for a refused option" || bad "make-sample wrote for a refused option"
expect 2 "make-sample --noise-um -1" -- "$lensqc" make-sample --quiet --kind sphere --noise-um -1 --out "$tmp/ms-noise"
grep -q "error: option --noise-um must be >= 0, got -1$" "$tmp/err" && ok "the noise's range names --noise-um" || bad "--noise-um -1: $(cat "$tmp/err")"
expect 2 "output folder that is a file" -- "$lensqc" make-sample --quiet --kind toric --out "$tmp/ms/truth.json"
one_line_error "output folder that is a file"

finish
