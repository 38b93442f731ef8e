/*
 * Equations of the powertrain plant (paper Section II.D, eqs. 4-25).
 *
 * Topology (series-parallel, two-wheel drive):
 *   engine -> clutch -> gearbox input shaft (+ motor1) -> 2-speed gearbox -> final drive
 *   -> axle (+ motor2 through its reduction gear) -> wheels -> vehicle.
 * With the clutch open the vehicle runs on the motors alone; with it locked the engine adds
 * its torque ahead of the gearbox (gearbox input torque = clutch output + motor1 torque):
 * parallel mode. In neutral, engine and motor1 turn together as a generator set while
 * motor2 drives: series mode.
 * The driveline is stiff: in gear every shaft downstream of the clutch turns at a fixed
 * ratio of the vehicle speed (eqs. 17, 18, 20), so the states are the vehicle speed, the
 * engine speed while the clutch slips, the gearbox input speed in neutral, and the battery
 * and motor thermal states.
 */
#include "maps.h"
#include "model.h"

#define ZERO_SPEED 1e-9     /* m/s: below this the vehicle is at rest */
#define SLIP_SMOOTH 0.5     /* rad/s: clutch friction sign is linear below this slip */
#define LOCK_SLIP 0.5       /* rad/s: a fully engaged clutch locks below this slip */
#define LOSS_SMOOTH 1.0     /* rad/s: drag torques fade in below this speed */
#define ENGINE_DRAG 0.02    /* N.m.s/rad: viscous drag of the engine side of the clutch */
#define IDLE_GAIN 0.02      /* throttle per rad/s of the idle speed governor */
#define CRANK_SPEED 31.4    /* rad/s (300 rpm): starter torque below this speed */
#define STARTER_TORQUE 60.0 /* N.m */
#define FUEL_LHV 43.0e6     /* J/kg, gasoline */
#define ENGINE_INDICATED_EFFICIENCY 0.38
#define HEAT_RATE 0.3       /* eq. 12 */

/* Loss model of a PM machine, P_loss = kc T^2 + ki |w| + kw |w|^3 + c0 (Larminie & Lowry). */
typedef struct {
    double cont_torque, peak_torque, cont_power, peak_power, max_speed;
    double kc, ki, kw, c0;
} Motor;

typedef struct {
    int neutral;
    double ratio, eta;                      /* engaged gear (ratio 0 in neutral) */
    double w_wh, w_gbo, w_gbi, w_m2, w_e;   /* shaft speeds, rad/s */
    double t_e, t_e_max, t_e_min, t_acc, fuel;
    double t_cl_in, t_cl_out, cap;
    double t1, t1_max, t1_min, p1;          /* motor1 torque, limits, electrical power */
    double t2, t2_max, t2_min, p2;
    double voc, r_dis, r_chg, p_dis, p_chg; /* battery */
    double i_b, v_b, p_loss;
    double t_whi, t_brake, t_wh_out;
    double m_eff, accel, alpha_gbi;         /* vehicle and gearbox input accelerations */
    unsigned events;
} Eval;

static double clamp(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

static double smooth_sign(double x, double width) { return clamp(x / width, -1.0, 1.0); }

static Motor motor1(const ModelData *d) {
    Motor m = {d->motor1_cont_torque, d->motor1_peak_torque, d->motor1_cont_power,
               d->motor1_peak_power, d->motor1_max_speed, 0.04, 1.2, 8e-6, 150.0};
    return m;
}

static Motor motor2(const ModelData *d) {
    Motor m = {d->motor2_cont_torque, d->motor2_peak_torque, d->motor2_cont_power,
               d->motor2_peak_power, d->motor2_max_speed, 0.02, 2.5, 1.5e-5, 250.0};
    return m;
}

/* Constant-torque / constant-power curve, fading to zero over the last 5 % of speed. */
static double torque_curve(double torque, double power, double max_speed, double w) {
    double aw = fabs(w);
    double t = aw * torque > power ? power / aw : torque;
    return t * clamp((max_speed - aw) / (0.05 * max_speed), 0.0, 1.0);
}

static double motor_cont_torque(const Motor *m, double w) {
    return torque_curve(m->cont_torque, m->cont_power, m->max_speed, w);
}

static double motor_power(const Motor *m, double t, double w) {
    double aw = fabs(w);
    return t * w + m->kc * t * t + m->ki * aw + m->kw * aw * aw * aw + m->c0;
}

/*
 * Torque range [lo, hi] (lo <= 0 <= hi) of a motor at speed w, heat index h, with at most
 * p_dis drawn from and p_chg fed to the battery. The electrical power is a parabola in the
 * torque; the bounds are its crossings with p_dis and -p_chg (eqs. 9-11).
 */
static void motor_limits(const Motor *m, double w, double h, double p_dis, double p_chg,
                         double *lo, double *hi) {
    double mech = motor_cont_torque(m, w) * h +
                  torque_curve(m->peak_torque, m->peak_power, m->max_speed, w) * (1.0 - h);
    double base = motor_power(m, 0.0, w);
    *hi = mech;
    *lo = -mech;
    double disc = w * w - 4.0 * m->kc * (base - p_dis);
    if (disc < 0.0) {
        *hi = 0.0;
        *lo = 0.0;
        return;
    }
    *hi = fmin(*hi, (-w + sqrt(disc)) / (2.0 * m->kc));
    *lo = fmax(*lo, (-w - sqrt(disc)) / (2.0 * m->kc));
    double qdisc = w * w - 4.0 * m->kc * (base + p_chg);
    if (qdisc > 0.0) { /* generating beyond the charge limit is possible at this speed */
        if (w > 0.0) *lo = fmax(*lo, (-w + sqrt(qdisc)) / (2.0 * m->kc));
        else *hi = fmin(*hi, (-w - sqrt(qdisc)) / (2.0 * m->kc));
    }
    *hi = fmax(*hi, 0.0);
    *lo = fmin(*lo, 0.0);
}

static double motor_command(double cmd, double lo, double hi) {
    return cmd >= 0.0 ? cmd * hi : -cmd * lo;
}

static double cell_capacity(const ModelData *d, double temp) {
    /* capacity grows slightly with temperature: 0.2 %/K around 25 degC, within -10 %/+5 % */
    return d->battery_capacity * clamp(1.0 + 0.002 * (temp - 298.15), 0.9, 1.05);
}

static void battery(const ModelData *d, const ModelState *s, Eval *e) {
    double n = d->battery_cells;
    e->voc = n * map_cell_ocv(s->soc, s->temp);
    e->r_dis = n * map_cell_r_discharge(s->soc, s->temp);
    e->r_chg = n * map_cell_r_charge(s->soc, s->temp);
    double vmin = n * d->cell_voltage_min, vmax = n * d->cell_voltage_max;
    double imax = d->battery_current_max;
    e->p_dis = e->voc > vmin ? vmin * (e->voc - vmin) / e->r_dis : 0.0;
    e->p_dis = fmax(fmin(e->p_dis, imax * (e->voc - e->r_dis * imax)), 0.0);
    e->p_chg = vmax > e->voc ? vmax * (vmax - e->voc) / e->r_chg : 0.0;
    e->p_chg = fmin(e->p_chg, imax * (e->voc + e->r_chg * imax));
}

/* Battery current for a power demand p (eqs. 5-7), written to avoid cancellation. */
static double battery_current(double voc, double r, double p, unsigned *events) {
    double disc = voc * voc - 4.0 * r * p;
    if (disc < 0.0) {
        *events |= MODEL_EVENT(EV_BATTERY_OVERLOAD);
        disc = 0.0;
    }
    return 2.0 * p / (voc + sqrt(disc));
}

static void engine(const ModelData *d, Eval *e) {
    double w = e->w_e;
    e->t_e_max = map_engine_wot(w);
    e->t_e_min = map_engine_ctt(w);
    e->t_e = 0.0;
    e->fuel = 0.0;
    if (!d->engine_on) return;
    double theta = d->engine_throttle;
    if (w < d->engine_idle_speed) { /* idle governor: hold idle against friction */
        double hold = -e->t_e_min / (e->t_e_max - e->t_e_min + 1e-9);
        theta = fmax(theta, clamp(hold + IDLE_GAIN * (d->engine_idle_speed - w), 0.0, 1.0));
    }
    if (w > d->engine_max_speed) {
        theta = 0.0;
        e->events |= MODEL_EVENT(EV_ENGINE_OVERSPEED);
    }
    if (theta > 0.0) { /* eq. 13; zero torque at zero throttle (fuel cut), as the paper says */
        e->t_e = (1.0 - theta) * e->t_e_min + theta * e->t_e_max;
        double indicated = e->t_e - e->t_e_min;
        e->fuel = fmax(indicated * w, 0.0) / (ENGINE_INDICATED_EFFICIENCY * FUEL_LHV);
    }
    if (w < CRANK_SPEED) e->t_e += STARTER_TORQUE;
}

static void motors(const ModelData *d, const ModelState *s, Eval *e) {
    Motor m1 = motor1(d), m2 = motor2(d);
    double p_dis = e->p_dis - d->electrical_accessory_power;
    double p_chg = e->p_chg + d->electrical_accessory_power;
    motor_limits(&m1, e->w_gbi, s->h1, p_dis, p_chg, &e->t1_min, &e->t1_max);
    motor_limits(&m2, e->w_m2, s->h2, p_dis, p_chg, &e->t2_min, &e->t2_max);
    if (fabs(e->w_gbi) > m1.max_speed || fabs(e->w_m2) > m2.max_speed)
        e->events |= MODEL_EVENT(EV_MOTOR_OVERSPEED);
    e->t1 = motor_command(d->motor1_cmd, e->t1_min, e->t1_max);
    e->t2 = motor_command(d->motor2_cmd, e->t2_min, e->t2_max);
    e->p1 = motor_power(&m1, e->t1, e->w_gbi);
    e->p2 = motor_power(&m2, e->t2, e->w_m2);
    /* each limit above assumed the whole battery; share it when both motors pull together */
    double total = e->p1 + e->p2;
    double k = 1.0;
    if (total > p_dis && total > 0.0) k = fmax(p_dis, 0.0) / total;
    else if (total < -p_chg) k = -p_chg / total;
    if (k < 1.0) {
        e->t1 *= k;
        e->t2 *= k;
        e->p1 = motor_power(&m1, e->t1, e->w_gbi);
        e->p2 = motor_power(&m2, e->t2, e->w_m2);
    }
    double p = e->p1 + e->p2 + d->electrical_accessory_power;
    double r = p >= 0.0 ? e->r_dis : e->r_chg;
    e->i_b = battery_current(e->voc, r, p, &e->events);
    e->v_b = e->voc - r * e->i_b;
    e->p_loss = e->i_b * e->i_b * r;
}

/* Torque after a gear of ratio n and efficiency eta, losses opposing the motion (eq. 16). */
static double gear_out(double t_in, double w_in, double n, double eta, double drag) {
    double dir = smooth_sign(w_in, LOSS_SMOOTH);
    return n * (t_in - ((1.0 - eta) * fabs(t_in) + drag) * dir);
}

static void driveline(const ModelData *d, const ModelState *s, Eval *e) {
    double rw = d->wheel_radius, fd = d->final_drive_ratio, r2 = d->motor2_reduction_ratio;
    e->neutral = d->gear == 0;
    e->ratio = d->gear == 2 ? d->gear2_ratio : (d->gear == 1 ? d->gear1_ratio : 0.0);
    e->eta = d->gear == 2 ? d->gear2_efficiency : d->gear1_efficiency;
    e->w_wh = s->v / rw;                 /* eq. 20 */
    e->w_gbo = e->w_wh * fd;             /* eq. 18 */
    e->w_gbi = e->neutral ? s->w_gbi : e->w_gbo * e->ratio; /* eq. 17 */
    e->w_m2 = e->w_wh * r2;
    e->w_e = s->locked ? e->w_gbi : s->w_e;
}

static void clutch(const ModelData *d, const ModelState *s, Eval *e) {
    double w = e->w_e;
    e->t_acc = d->accessory_power / fmax(w, d->engine_idle_speed) * clamp(w / 10.0, 0.0, 1.0);
    e->t_cl_in = e->t_e - e->t_acc - ENGINE_DRAG * w;
    e->cap = d->clutch_slip_torque_max * d->clutch_cmd;
    /* eq. 15; when locked, the engine inertia turns with the gearbox input shaft */
    e->t_cl_out = s->locked ? e->t_cl_in : e->cap * smooth_sign(w - e->w_gbi, SLIP_SMOOTH);
}

static void vehicle(const ModelData *d, const ModelState *s, Eval *e) {
    double rw = d->wheel_radius, fd = d->final_drive_ratio, r2 = d->motor2_reduction_ratio;
    double m = d->vehicle_mass, g = d->gravity, n = fd * e->ratio;
    double t_shaft = e->t_cl_out + e->t1; /* gearbox input torque (eq. 16) */
    double j_shaft = d->motor1_inertia + d->gearbox_inertia + (s->locked ? d->engine_inertia : 0.0);
    double t_gbo = 0.0;
    if (e->neutral)
        e->alpha_gbi = (t_shaft - d->gearbox_spin_loss * smooth_sign(e->w_gbi, LOSS_SMOOTH)) / j_shaft;
    else
        t_gbo = gear_out(t_shaft, e->w_gbi, e->ratio, e->eta, d->gearbox_spin_loss);
    double t_fd = gear_out(t_gbo, e->w_gbo, fd, d->final_drive_efficiency, 0.0);  /* eq. 19 */
    e->t_whi = t_fd + gear_out(e->t2, e->w_m2, r2, d->motor2_reduction_efficiency, 0.0);
    double j = d->wheel_inertia + r2 * r2 * d->motor2_inertia + n * n * j_shaft;
    e->m_eff = m + j / (rw * rw);
    double f_drive = e->t_whi / rw - m * g * sin(d->road_grade)                   /* eq. 24 */
                     - 0.5 * d->air_density * d->drag_coefficient * d->frontal_area * s->v *
                           fabs(s->v);                                               /* eq. 25 */
    double t_roll = d->rolling_resistance * m * g * cos(d->road_grade) * rw;
    double t_brake = d->wheel_brake_cmd * d->brake_torque_max;                      /* eq. 22 */
    double f_fric = (t_roll + t_brake) / rw;
    double f_applied; /* friction force actually acting, signed against the motion */
    if (fabs(s->v) > ZERO_SPEED) f_applied = f_fric * (s->v > 0.0 ? 1.0 : -1.0);
    else if (fabs(f_drive) <= f_fric) f_applied = f_drive; /* held at rest */
    else f_applied = f_fric * (f_drive > 0.0 ? 1.0 : -1.0);
    double share = f_fric > 0.0 ? f_applied / f_fric : 0.0;
    e->t_brake = share * t_brake;
    e->t_wh_out = e->t_whi - share * (t_roll + t_brake);                            /* eq. 21 */
    e->accel = (f_drive - f_applied) / e->m_eff;                                     /* eq. 23 */
    if (!e->neutral) e->alpha_gbi = n / rw * e->accel;
}

static void evaluate(const ModelData *d, Eval *e) {
    const ModelState *s = &d->s;
    e->events = 0;
    driveline(d, s, e);
    battery(d, s, e);
    engine(d, e);
    motors(d, s, e);
    clutch(d, s, e);
    vehicle(d, s, e);
}

static double heat_index(const Motor *m, double h, double t, double w, double dt, double tc) {
    double cont = fmax(motor_cont_torque(m, w), 1e-3 * m->cont_torque);
    return clamp(h + HEAT_RATE / tc * (fabs(t / cont) - 1.0) * dt, 0.0, 1.0);  /* eq. 12 */
}

static void clutch_transition(const ModelData *d, ModelState *s, const Eval *e, double w_gbi,
                              double dt) {
    int engaged = d->clutch_cmd >= 1.0 - 1e-9;
    if (s->locked) {
        /* torque the clutch must carry to keep the engine turning with the gearbox input */
        double t_needed = e->t_cl_in - d->engine_inertia * e->alpha_gbi;
        if (!engaged || fabs(t_needed) > e->cap) {
            s->locked = 0;
            s->w_e = w_gbi;
        }
        return;
    }
    double slip_before = s->w_e - e->w_gbi;
    s->w_e = fmax(s->w_e + (e->t_cl_in - e->t_cl_out) / d->engine_inertia * dt, 0.0); /* eq. 14 */
    double slip_after = s->w_e - w_gbi;
    if (engaged && (fabs(slip_after) < LOCK_SLIP || slip_before * slip_after < 0.0)) {
        s->locked = 1;
        s->w_e = w_gbi;
    }
}

void model_substep(ModelData *d, double dt) {
    ModelState *s = &d->s;
    Eval e;
    evaluate(d, &e);
    d->events |= e.events;
    double v_new = s->v + e.accel * dt;
    if (s->v * v_new < 0.0) v_new = 0.0; /* friction stops the vehicle, never reverses it */
    double w_gbi_new = e.neutral ? e.w_gbi + e.alpha_gbi * dt
                                 : v_new / d->wheel_radius * d->final_drive_ratio * e.ratio;
    clutch_transition(d, s, &e, w_gbi_new, dt);
    s->w_gbi = w_gbi_new;
    Motor m1 = motor1(d), m2 = motor2(d);
    s->h1 = heat_index(&m1, s->h1, e.t1, e.w_gbi, dt, d->motor1_time_constant);
    s->h2 = heat_index(&m2, s->h2, e.t2, e.w_m2, dt, d->motor2_time_constant);
    s->soc -= e.i_b * dt / (3600.0 * cell_capacity(d, s->temp));                     /* eq. 8 */
    if (s->soc < 0.0 || s->soc > 1.0) {
        d->events |= MODEL_EVENT(EV_SOC_LIMIT);
        s->soc = clamp(s->soc, 0.0, 1.0);
    }
    s->temp += (e.p_loss - d->battery_cooling * (s->temp - d->ambient_temperature)) /
               d->battery_thermal_mass * dt;
    s->dist += 0.5 * (s->v + v_new) * dt;
    s->v = v_new;
}

const char *model_check_parameters(const ModelData *d) {
    if (d->motor1_peak_torque < d->motor1_cont_torque) return "motor1_peak_torque < motor1_cont_torque";
    if (d->motor2_peak_torque < d->motor2_cont_torque) return "motor2_peak_torque < motor2_cont_torque";
    if (d->motor1_peak_power < d->motor1_cont_power) return "motor1_peak_power < motor1_cont_power";
    if (d->motor2_peak_power < d->motor2_cont_power) return "motor2_peak_power < motor2_cont_power";
    if (d->cell_voltage_max <= d->cell_voltage_min) return "cell_voltage_max <= cell_voltage_min";
    if (d->engine_max_speed <= d->engine_idle_speed) return "engine_max_speed <= engine_idle_speed";
    return NULL;
}

void model_initialize(ModelData *d) {
    d->vehicle_mass = d->body_mass + d->engine_mass + d->motor1_mass + d->motor2_mass +
                      d->battery_mass + d->transmission_mass + d->cargo_mass;
    ModelState *s = &d->s;
    s->v = d->vehicle_speed_init;
    s->w_e = 0.0;
    s->w_gbi = d->vehicle_speed_init / d->wheel_radius * d->final_drive_ratio *
               (d->gear == 2 ? d->gear2_ratio : (d->gear == 1 ? d->gear1_ratio : 0.0));
    s->soc = d->battery_soc_init;
    s->temp = d->battery_temperature_init;
    s->h1 = 0.0;
    s->h2 = 0.0;
    s->dist = 0.0;
    s->locked = 0;
    model_update_outputs(d);
}

void model_update_outputs(ModelData *d) {
    const ModelState *s = &d->s;
    Eval e;
    evaluate(d, &e);
    d->events |= e.events;
    d->battery_soc = s->soc;
    d->battery_temperature = s->temp;
    d->battery_current = e.i_b;
    d->battery_voltage = e.v_b;
    d->battery_ocv = e.voc;
    d->battery_loss_power = e.p_loss;
    d->battery_power_discharge_max = e.p_dis;
    d->battery_power_charge_max = e.p_chg;
    d->gearbox_speed = e.w_gbo;
    d->wheel_input_speed = e.w_wh;
    d->wheel_output_speed = e.w_wh;
    d->wheel_torque = e.t_wh_out;
    d->vehicle_speed = s->v;
    d->motor1_speed = e.w_gbi;
    d->motor1_current = e.p1 / e.v_b;
    d->clutch_input_speed = e.w_e;
    d->motor2_speed = e.w_m2;
    d->motor2_current = e.p2 / e.v_b;
    d->engine_speed = e.w_e;
    d->clutch_output_speed = e.w_gbi;
    d->accessory_torque = e.t_acc;
    d->engine_torque = e.t_e;
    d->engine_torque_max = e.t_e_max;
    d->engine_torque_min = e.t_e_min;
    d->engine_fuel_rate = e.fuel;
    d->clutch_torque = e.t_cl_out;
    d->clutch_locked = s->locked;
    d->motor1_torque = e.t1;
    d->motor1_torque_max = e.t1_max;
    d->motor1_torque_min = e.t1_min;
    d->motor1_heat_index = s->h1;
    d->motor2_torque = e.t2;
    d->motor2_torque_max = e.t2_max;
    d->motor2_torque_min = e.t2_min;
    d->motor2_heat_index = s->h2;
    d->brake_torque = e.t_brake;
    d->vehicle_acceleration = e.accel;
    d->distance = s->dist;
}
