/* examples/sfun_wb_${top}.c — the exported ${top} controller as a Simulink S-function
 * (Level-2 C MEX), discrete at ${rate_hz} Hz.
 *
 * Ports: input 1 the reference preview r(k) … [um], width WB_${TOP}_PREVIEW; input 2 the
 * measurement y(k−1) [um]; output 1 the command u(k) [V]; output 2 the controller's internals,
 * width WB_${TOP}_N_INTERNALS, in the order wb_${top}.h lists. Parameter 1: the plant's command
 * at rest [V] (${rest_u} for the plant it was exported for). The controller lives in a DWork
 * vector: no allocation. It is reset at the first sample, from that sample's measurement.
 *
 * Build in MATLAB, from this folder:
 *   mex -I.. sfun_wb_${top}.c ${sources}
 * and use the block "S-Function" with the name sfun_wb_${top} and the parameter above.
 */
#define S_FUNCTION_NAME sfun_wb_${top}
#define S_FUNCTION_LEVEL 2

#include "simstruc.h"
#include "wb_${top}.h"

static void mdlInitializeSizes(SimStruct *S)
{
    ssSetNumSFcnParams(S, 1);
    if (ssGetNumSFcnParams(S) != ssGetSFcnParamsCount(S))
        return;
    ssSetNumContStates(S, 0);
    ssSetNumDiscStates(S, 0);
    if (!ssSetNumInputPorts(S, 2))
        return;
    ssSetInputPortWidth(S, 0, WB_${TOP}_PREVIEW);
    ssSetInputPortDirectFeedThrough(S, 0, 1);
    ssSetInputPortRequiredContiguous(S, 0, 1);
    ssSetInputPortWidth(S, 1, 1);
    ssSetInputPortDirectFeedThrough(S, 1, 1);
    ssSetInputPortRequiredContiguous(S, 1, 1);
    if (!ssSetNumOutputPorts(S, 2))
        return;
    ssSetOutputPortWidth(S, 0, 1);
    ssSetOutputPortWidth(S, 1, WB_${TOP}_N_INTERNALS);
    ssSetNumSampleTimes(S, 1);
    ssSetNumDWork(S, 2);
    ssSetDWorkWidth(S, 0, (int_T)sizeof(wb_${top}));
    ssSetDWorkDataType(S, 0, SS_UINT8);
    ssSetDWorkWidth(S, 1, 1);
    ssSetDWorkDataType(S, 1, SS_INT32);
    ssSetOptions(S, SS_OPTION_EXCEPTION_FREE_CODE);
}

static void mdlInitializeSampleTimes(SimStruct *S)
{
    ssSetSampleTime(S, 0, 1.0 / ${rate_hz});
    ssSetOffsetTime(S, 0, 0.0);
}

#define MDL_START
static void mdlStart(SimStruct *S)
{
    int32_T *started = (int32_T *)ssGetDWork(S, 1);
    started[0] = 0;
}

static void mdlOutputs(SimStruct *S, int_T tid)
{
    const real_T *r = ssGetInputPortRealSignal(S, 0);
    const real_T *y = ssGetInputPortRealSignal(S, 1);
    real_T *u = ssGetOutputPortRealSignal(S, 0);
    real_T *internals = ssGetOutputPortRealSignal(S, 1);
    wb_${top} *c = (wb_${top} *)ssGetDWork(S, 0);
    int32_T *started = (int32_T *)ssGetDWork(S, 1);
    wb_real preview[WB_${TOP}_PREVIEW], values[WB_${TOP}_N_INTERNALS];
    int j;
    (void)tid;
    if (!started[0]) {
        wb_${top}_reset(c, (wb_real)y[0], (wb_real)mxGetScalar(ssGetSFcnParam(S, 0)));
        started[0] = 1;
    }
    for (j = 0; j < WB_${TOP}_PREVIEW; ++j)
        preview[j] = (wb_real)r[j];
    u[0] = (real_T)wb_${top}_step(c, preview, (wb_real)y[0]);
    wb_${top}_internals(c, values);
    for (j = 0; j < WB_${TOP}_N_INTERNALS; ++j)
        internals[j] = (real_T)values[j];
}

static void mdlTerminate(SimStruct *S)
{
    (void)S;
}

#ifdef MATLAB_MEX_FILE
#include "simulink.c"
#else
#include "cg_sfun.h"
#endif
