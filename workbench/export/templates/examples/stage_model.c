/* the stand-in stage: the exported model's own free run, from rest */
static wb_narmax_run stage;
static wb_real stage_y;

static void stage_reset(void)
{
    wb_real y0[WB_NA_N], u0[WB_NA_N];
    int i;
    for (i = 0; i < WB_NA_N; ++i) {
        y0[i] = (wb_real)REST_DISPLACEMENT_UM;
        u0[i] = (wb_real)REST_COMMAND_V;
    }
    wb_narmax_start(&stage, y0, u0);
    stage_y = (wb_real)REST_DISPLACEMENT_UM;
}

static wb_real read_sensor_um(void)
{
    return stage_y;
}

static void write_command_v(wb_real u)
{
    stage_y = wb_narmax_free_step(&stage, u);
}
