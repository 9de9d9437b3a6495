"""The export folder's README and examples (a fixed-rate loop, a Simulink S-function, a free
run), filled from what was exported and how it was verified."""

from __future__ import annotations

import string

from workbench.export.cgen import Generated, num, template

UNIT_TEXT = {
    "wb_real.h": "the arithmetic: `wb_real` is {real}; math functions and literals follow it",
    "wb_narmax.h": "the model: sizes, the state a prediction starts from, the API",
    "wb_narmax.c": "its weights and scalings as constant tables, the one-step recursion, the "
                   "creep inversion, the predictor over a horizon with exact first and second "
                   "derivatives in the decisions (eq. 12, 13)",
    "wb_linalg.h": "Cholesky factorisation and solve",
    "wb_linalg.c": "(Algorithm 2's positive-definiteness test; DL-MPC's normal equations)",
    "wb_nmpc.h": "NMPC-LM: settings, the controller's state, the API",
    "wb_nmpc.c": "Algorithm 2 (true Hessian, Cholesky with λ ← 4λ, gain-ratio updates), the "
                 "filtered or model state, the command limits",
    "wb_dlmpc.h": "DL-MPC: settings, state, API", "wb_dlmpc.c": "eq. 4–6",
    "wb_pid.h": "PID: gains, state, API", "wb_pid.c": "the positional PID with anti-windup",
    "host/wb_host.h": "host-only (POSIX): replay of recorded inputs, step timing",
    "host/wb_host.c": "(what the workbench's binding, verification and benchmark run)",
}

CALL = {
    "controller": """```c
#include "wb_{top}.h"

static wb_{top} ctl;                 /* all state, fixed size: static or on a long-lived stack */

wb_{top}_reset(&ctl, y_rest_um, u_rest_v);  /* once, at rest */
/* every period k, at {rate} Hz: */
wb_real r[WB_{TOP}_PREVIEW];         /* r[j] = r(k + j): where sample k + j should be [um] */
wb_real u = wb_{top}_step(&ctl, r, y_um);   /* y_um = y(k−1), the latest reading [um] */
/* apply u [V] for this period; wb_{top}_internals(&ctl, out) for the logged values */
```""",
    "narmax": """```c
#include "wb_narmax.h"

wb_narmax_run run;
wb_narmax_start(&run, y_first_um, u_first_v);      /* the first WB_NA samples (oldest first) */
wb_real y = wb_narmax_free_step(&run, u_v);        /* each next command [V] -> y(k) [um] */

/* or, as a controller keeps it, from measurements: */
wb_narmax_state s;
wb_narmax_reset(&s, y_rest_um, u_rest_v);
wb_narmax_measured(&s, y_um);                      /* y(k−1) */
wb_narmax_predict(&s, dU, nu, n2, 0, yhat, 0, 0, &work);  /* ŷ(k…k+n2−1), normalised */
wb_narmax_commanded(&s, u_v);                      /* the u(k) applied */
```""",
}


def _files_table(gen: Generated, extra: dict[str, str]) -> str:
    real = "double" if gen.precision == "double" else "float"
    rows = [f"| `{name}` | {UNIT_TEXT.get(name, '').format(real=real)} |"
            for name in sorted(gen.files, key=lambda n: (n.startswith("host"), n))]
    rows += [f"| `{name}` | {text} |" for name, text in extra.items()]
    return "| file | what |\n|---|---|\n" + "\n".join(rows)


def examples(gen: Generated, rec_values: dict) -> dict[str, str]:
    """The examples for ``gen``'s top unit; ``rec_values`` carries the rest and reference of
    the verification record (rest_u, rest_y, ref_lo, ref_hi) and the rate, the stage's gain."""
    top = gen.top
    sources = " ".join(f"../{s}" for s in gen.sources)
    values = {"top": top, "TOP": top.upper(), "sources": sources,
              **{k: num(v) if isinstance(v, float) else v for k, v in rec_values.items()}}
    if top == "narmax":
        return {"examples/free_run.c": template("examples/free_run.c").substitute(values),
                "examples/sfun_wb_narmax.c": template("examples/sfun_model.c")
                .substitute(values)}
    has_model = "wb_narmax.h" in gen.files
    stage = template("examples/stage_model.c" if has_model else "examples/stage_lag.c")
    values["stage"] = stage.substitute(values)
    values["stage_what"] = ("the exported model's own free run" if has_model else
                            "a first-order lag of the plant's static gain")
    return {"examples/loop.c": template("examples/loop.c").substitute(values),
            f"examples/sfun_wb_{top}.c": template("examples/sfun_controller.c")
            .substitute(values)}


def _verified(manifest: dict) -> str:
    v = manifest.get("verified")
    if not v:
        return ("**Not verified**: written with `--no-compile`, so the C was neither compiled "
                "nor compared with the Python runtime. Export again without it to verify.")
    src = v["source"]
    if src.get("kind") == "closed-loop trials":
        return (f"Verified at export, in closed loop (a float controller: `docs/export.md`): the "
                f"Python controller and this C, compiled with `{manifest['compile']['compiler']}"
                f" {' '.join(manifest['compile']['flags'])}`, each ran {v['steps']} steps on "
                f"`{src['plant']}` (seed {src['seed']}, the same reference); their commands "
                f"agree to {v['max_rel_diff']:.3g} relative (max |Δ| / max |value|; bound "
                f"{v['bound']:g}) and their tracking RMS to a ratio of {v['rms_ratio']:.4f} "
                f"({v['rms_um']['c'] * 1e3:.4g} against {v['rms_um']['python'] * 1e3:.4g} nm).")
    what = (f"the logged trial `{src['path']}`" if src.get("kind") == "log" else
            f"a trial of the Python controller on `{src.get('plant')}` (seed {src.get('seed')})"
            if src.get("kind") == "trial" else src.get("description", "a command record"))
    quantity = "commands" if manifest["top"] != "narmax" else "free-run outputs"
    return (f"Verified at export: the C (compiled with `{manifest['compile']['compiler']} "
            f"{' '.join(manifest['compile']['flags'])}`) and the Python runtime ran the same "
            f"{v['steps']} steps of {what}, open loop on its recorded inputs; their {quantity} "
            f"agree to {v['max_rel_diff']:.3g} relative (max |Δ| / max |value|; bound "
            f"{v['bound']:g}), {v['identical_steps']} of {v['steps']} steps to the last bit. "
            + (f"The C step took p50 {v['c_step_ns']['p50'] / 1e3:.2f} µs, p99 "
               f"{v['c_step_ns']['p99'] / 1e3:.2f} µs on the exporting machine."
               if "c_step_ns" in v else ""))


def readme(gen: Generated, manifest: dict, extra: dict[str, str]) -> str:
    top = gen.top
    kind = "narmax" if top == "narmax" else "controller"
    rate = manifest.get("rate_hz")
    call = CALL[kind].format(top=top, TOP=top.upper(), rate=f"{rate:g}" if rate else "?")
    settings = "\n".join(f"- `{k}` = {v}" for k, v in manifest.get("settings", {}).items())
    text = string.Template(_README).substitute(
        title=manifest["title"], what=manifest["what"], files=_files_table(gen, extra),
        call=call, precision=gen.precision, verified=_verified(manifest),
        sources=" ".join(gen.sources), settings=settings or "- (none)",
        units=_UNITS[kind], examples=_EXAMPLES[kind].format(top=top))
    return text


_EXAMPLES = {
    "controller": "a plain fixed-rate loop (`loop.c`, POSIX, runnable against a stand-in "
                  "stage) and a Simulink S-function (`sfun_wb_{top}.c`, Level-2 C MEX)",
    "narmax": "a free run over a command record (`free_run.c`) and a Simulink S-function of "
              "the model as a plant (`sfun_wb_narmax.c`, Level-2 C MEX)",
}

_UNITS = {
    "controller": """Units: displacement in µm, command in V, as the workbench logs them; the
controller normalises internally with the model's scalings. Timing, as in the workbench's
loop: at period k the controller has the latest reading y(k−1) and the reference preview
r(k) … (r(k) is where the sample at the end of period k should be); u(k) is held over period k.
The command is clamped to the plant's range and slew limit inside the step; keep an
independent safety clamp of your own as well.""",
    "narmax": """Units: displacement in µm, command in V. The recursion runs in the model's
normalised coordinates (u_n = (u − u_mean)/u_std, y_n = (y − y_mean)/y_std) and keeps
creep-free output lags y_nc and the creep states z_i; `wb_narmax_free_step` returns
y = y_nc + Σ c_i z_i in µm.""",
}

_README = """# ${title}

${what}

Self-contained C99: no dynamic allocation, no dependency beyond `libm`, every array sized at
compile time from the model's dimensions. Generated by `workbench export`; the workbench's
`docs/export.md` explains every field. Export again rather than edit.

${files}

## Calling it

${call}

${units}

## Settings

${settings}

## Building

    cc -std=c99 -O3 -ffp-contract=off -c ${sources}    # plus the target's -march / -mcpu

Arithmetic: `${precision}` (`wb_real.h`; export with `--float` or without it for the other).
The verification compiled these files with `-O3 -march=native -ffp-contract=off
-fno-math-errno` on the exporting PC. Any `-O` level and any `-march`/`-mcpu` keep the
verified results as long as IEEE semantics stay: no `-ffast-math` and no floating-point
contraction into fused multiply-adds (`-ffp-contract=off`: GCC's default under `-std=c99`,
not without it, nor of every embedded compiler). Those change the last bits, not the
algorithm — but the controller's commands feed its own predictions, and last-bit
differences then grow over thousands of periods (`docs/export.md`, Measured).

## Verification

${verified}

## Examples

`examples/` holds ${examples}; each file's head says how to build it. `host/` holds what
the workbench's binding uses on a PC: recorded inputs run through the unit, each step timed.
"""
