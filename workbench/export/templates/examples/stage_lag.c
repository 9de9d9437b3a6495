/* the stand-in stage: a first-order lag (1 ms) of the plant's measured static gain */
#define GAIN_UM_PER_V ${gain}
static double stage_y;

static void stage_reset(void)
{
    stage_y = REST_DISPLACEMENT_UM;
}

static wb_real read_sensor_um(void)
{
    return (wb_real)stage_y;
}

static void write_command_v(wb_real u)
{
    const double a = exp(-1.0 / (1e-3 * RATE_HZ));
    double target = REST_DISPLACEMENT_UM + GAIN_UM_PER_V * ((double)u - REST_COMMAND_V);
    stage_y = a * stage_y + (1.0 - a) * target;
}
