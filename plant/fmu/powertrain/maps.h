/*
 * Component maps of the powertrain and their interpolation. Where each figure comes from is
 * explained in the project README ("Component data").
 */
#ifndef RBS_POWERTRAIN_MAPS_H
#define RBS_POWERTRAIN_MAPS_H

/* Linear interpolation in a table of n points, held constant beyond its ends. */
double map_interp1(const double *x, const double *y, int n, double xq);

/* Cell open circuit voltage, V, at state of charge soc and temperature t (K). */
double map_cell_ocv(double soc, double t);

/* Cell internal resistance, Ohm, while discharging / charging (eq. 4, Figs. 5-6). */
double map_cell_r_discharge(double soc, double t);
double map_cell_r_charge(double soc, double t);

/* Engine wide-open-throttle and closed-throttle torque, N.m, at speed w (rad/s) (Fig. 9). */
double map_engine_wot(double w);
double map_engine_ctt(double w);

#endif
