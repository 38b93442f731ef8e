/*
 * Component maps. Tables are indexed by state of charge (0, 0.1, ..., 1) and cell
 * temperature (-10, 0, 25, 45 degC), or by engine speed.
 */
#include "maps.h"

#define N_SOC 11
#define N_TEMP 4
#define RPM (3.14159265358979323846 / 30.0)

static const double SOC_GRID[N_SOC] = {0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0};
static const double TEMP_GRID[N_TEMP] = {263.15, 273.15, 298.15, 318.15};

/* Open circuit voltage of one cell, V: a high-power Li-ion (NMC/LMO) curve, 3.65 V nominal,
 * with a small positive temperature coefficient. */
static const double CELL_OCV[N_TEMP][N_SOC] = {
    /* -10 degC */ {3.1900, 3.4900, 3.5700, 3.6100, 3.6500, 3.6900, 3.7500, 3.8300, 3.9100, 3.9900, 4.0900},
    /*   0 degC */ {3.1940, 3.4940, 3.5740, 3.6140, 3.6540, 3.6940, 3.7540, 3.8340, 3.9140, 3.9940, 4.0940},
    /*  25 degC */ {3.2000, 3.5000, 3.5800, 3.6200, 3.6600, 3.7000, 3.7600, 3.8400, 3.9200, 4.0000, 4.1000},
    /*  45 degC */ {3.2030, 3.5030, 3.5830, 3.6230, 3.6630, 3.7030, 3.7630, 3.8430, 3.9230, 4.0030, 4.1030},
};

/* Internal resistance of one cell, mOhm. The 25 degC rows are scaled to the other
 * temperatures by the Arrhenius factor exp(2500 K (1/T - 1/298.15 K)). Discharge resistance
 * rises at low state of charge, charge resistance at high state of charge. */
static const double CELL_R_DISCHARGE[N_TEMP][N_SOC] = {
    /* -10 degC */ {14.0314, 10.9811, 9.7610, 9.1509, 8.8459, 8.6934, 8.6934, 8.8459, 8.9984, 9.3035, 9.7610},
    /*   0 degC */ {9.9095, 7.7553, 6.8936, 6.4627, 6.2473, 6.1396, 6.1396, 6.2473, 6.3550, 6.5704, 6.8936},
    /*  25 degC */ {4.6000, 3.6000, 3.2000, 3.0000, 2.9000, 2.8500, 2.8500, 2.9000, 2.9500, 3.0500, 3.2000},
    /*  45 degC */ {2.7154, 2.1251, 1.8890, 1.7709, 1.7119, 1.6824, 1.6824, 1.7119, 1.7414, 1.8004, 1.8890},
};
static const double CELL_R_CHARGE[N_TEMP][N_SOC] = {
    /* -10 degC */ {10.0660, 9.4560, 9.1509, 8.9984, 8.9984, 9.1509, 9.3035, 9.6085, 10.2185, 11.2862, 13.1163},
    /*   0 degC */ {7.1090, 6.6782, 6.4627, 6.3550, 6.3550, 6.4627, 6.5704, 6.7859, 7.2167, 7.9707, 9.2632},
    /*  25 degC */ {3.3000, 3.1000, 3.0000, 2.9500, 2.9500, 3.0000, 3.0500, 3.1500, 3.3500, 3.7000, 4.3000},
    /*  45 degC */ {1.9480, 1.8300, 1.7709, 1.7414, 1.7414, 1.7709, 1.8004, 1.8595, 1.9775, 2.1841, 2.5383},
};

/* Engine torque curves, N.m, of a 1.5 l Atkinson-cycle engine rated 57 kW at 5000 rpm and
 * 115 N.m at 4200 rpm; closed-throttle torque is friction and pumping loss. */
#define N_ENGINE 14
static const double ENGINE_SPEED[N_ENGINE] = {
    0 * RPM, 800 * RPM, 1000 * RPM, 1500 * RPM, 2000 * RPM, 2500 * RPM, 3000 * RPM,
    3500 * RPM, 4000 * RPM, 4200 * RPM, 4500 * RPM, 5000 * RPM, 5500 * RPM, 6000 * RPM};
static const double ENGINE_WOT[N_ENGINE] = {
    0.0, 80.0, 95.0, 100.0, 104.0, 107.0, 110.0, 112.0, 114.0, 115.0, 114.0, 108.9, 95.0, 0.0};
static const double ENGINE_CTT[N_ENGINE] = {
    -5.0, -8.0, -8.5, -9.5, -10.5, -11.5, -12.5, -13.5, -14.5, -15.0, -15.5, -16.5, -17.5, -18.5};

double map_interp1(const double *x, const double *y, int n, double xq) {
    if (xq <= x[0]) return y[0];
    if (xq >= x[n - 1]) return y[n - 1];
    int i = 0;
    while (xq > x[i + 1]) i++;
    double f = (xq - x[i]) / (x[i + 1] - x[i]);
    return y[i] + f * (y[i + 1] - y[i]);
}

/* Index and fraction of xq in a grid, clamped to its ends. */
static void locate(const double *x, int n, double xq, int *i, double *f) {
    if (xq <= x[0]) { *i = 0; *f = 0.0; return; }
    if (xq >= x[n - 1]) { *i = n - 2; *f = 1.0; return; }
    int k = 0;
    while (xq > x[k + 1]) k++;
    *i = k;
    *f = (xq - x[k]) / (x[k + 1] - x[k]);
}

static double interp_soc_temp(const double table[N_TEMP][N_SOC], double soc, double t) {
    int i, j;
    double fs, ft;
    locate(SOC_GRID, N_SOC, soc, &i, &fs);
    locate(TEMP_GRID, N_TEMP, t, &j, &ft);
    double lo = table[j][i] + fs * (table[j][i + 1] - table[j][i]);
    double hi = table[j + 1][i] + fs * (table[j + 1][i + 1] - table[j + 1][i]);
    return lo + ft * (hi - lo);
}

double map_cell_ocv(double soc, double t) { return interp_soc_temp(CELL_OCV, soc, t); }

double map_cell_r_discharge(double soc, double t) {
    return 1e-3 * interp_soc_temp(CELL_R_DISCHARGE, soc, t);
}

double map_cell_r_charge(double soc, double t) {
    return 1e-3 * interp_soc_temp(CELL_R_CHARGE, soc, t);
}

double map_engine_wot(double w) { return map_interp1(ENGINE_SPEED, ENGINE_WOT, N_ENGINE, w); }

double map_engine_ctt(double w) { return map_interp1(ENGINE_SPEED, ENGINE_CTT, N_ENGINE, w); }
