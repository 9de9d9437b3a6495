/* examples/sfun_wb_narmax.c — the exported model as a Simulink S-function (Level-2 C MEX),
 * discrete at ${rate_hz} Hz: input the command u(k) [V], output the model's displacement
 * y(k) [um], run free from its own outputs (a plant model for simulation). Parameters: the
 * rest command [V] and displacement [um] it starts settled at. The run lives in a DWork
 * vector: no allocation.
 *
 * Build in MATLAB, from this folder:  mex -I.. sfun_wb_narmax.c ../wb_narmax.c
 */
#define S_FUNCTION_NAME sfun_wb_narmax
#define S_FUNCTION_LEVEL 2

#include "simstruc.h"
#include "wb_narmax.h"

static void mdlInitializeSizes(SimStruct *S)
{
    ssSetNumSFcnParams(S, 2);
    if (ssGetNumSFcnParams(S) != ssGetSFcnParamsCount(S))
        return;
    ssSetNumContStates(S, 0);
    ssSetNumDiscStates(S, 0);
    if (!ssSetNumInputPorts(S, 1))
        return;
    ssSetInputPortWidth(S, 0, 1);
    ssSetInputPortDirectFeedThrough(S, 0, 1);
    ssSetInputPortRequiredContiguous(S, 0, 1);
    if (!ssSetNumOutputPorts(S, 1))
        return;
    ssSetOutputPortWidth(S, 0, 1);
    ssSetNumSampleTimes(S, 1);
    ssSetNumDWork(S, 1);
    ssSetDWorkWidth(S, 0, (int_T)sizeof(wb_narmax_run));
    ssSetDWorkDataType(S, 0, SS_UINT8);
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
    wb_narmax_run *r = (wb_narmax_run *)ssGetDWork(S, 0);
    wb_real y0[WB_NA_N], u0[WB_NA_N];
    int i;
    for (i = 0; i < WB_NA_N; ++i) {
        u0[i] = (wb_real)mxGetScalar(ssGetSFcnParam(S, 0));
        y0[i] = (wb_real)mxGetScalar(ssGetSFcnParam(S, 1));
    }
    wb_narmax_start(r, y0, u0);
}

static void mdlOutputs(SimStruct *S, int_T tid)
{
    const real_T *u = ssGetInputPortRealSignal(S, 0);
    real_T *y = ssGetOutputPortRealSignal(S, 0);
    (void)tid;
    y[0] = (real_T)wb_narmax_free_step((wb_narmax_run *)ssGetDWork(S, 0), (wb_real)u[0]);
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
