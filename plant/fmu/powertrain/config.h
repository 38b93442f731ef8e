/*
 * Powertrain plant of the series-parallel HEV regenerative braking system:
 * identity, variable table and internal states. See model.h for the table format.
 *
 * Specifications from the paper's Appendix A; every other figure is ours and is
 * explained in the project README (section "Component data").
 */
#ifndef RBS_POWERTRAIN_CONFIG_H
#define RBS_POWERTRAIN_CONFIG_H

#define MODEL_IDENTIFIER "Powertrain"
#define MODEL_GUID "{122be442-0343-47f8-a26a-b99defefab72}"

/* clang-format off */
#define VARIABLES(X) \
    /* vehicle (Appendix A: body 800 kg, A = 1.8 m2, Cd = 0.38) */ \
    X(REAL,    PARAMETER,  FIXED,      body_mass,                 800.0,   1.0,    NOLIM, "kg",     "Vehicle body mass") \
    X(REAL,    PARAMETER,  FIXED,      engine_mass,               115.0,   0.0,    NOLIM, "kg",     "Engine mass with its accessories") \
    X(REAL,    PARAMETER,  FIXED,      motor1_mass,               45.0,    0.0,    NOLIM, "kg",     "Motor1 mass with inverter") \
    X(REAL,    PARAMETER,  FIXED,      motor2_mass,               110.0,   0.0,    NOLIM, "kg",     "Motor2 mass with inverter") \
    X(REAL,    PARAMETER,  FIXED,      battery_mass,              40.0,    0.0,    NOLIM, "kg",     "Battery pack mass") \
    X(REAL,    PARAMETER,  FIXED,      transmission_mass,         55.0,    0.0,    NOLIM, "kg",     "Clutch, gearbox and final drive mass") \
    X(REAL,    PARAMETER,  FIXED,      cargo_mass,                0.0,     0.0,    NOLIM, "kg",     "Driver, passengers and cargo") \
    X(REAL,    CALCULATED, FIXED,      vehicle_mass,              0.0,     NOLIM,  NOLIM, "kg",     "Total vehicle mass: body plus components plus cargo") \
    X(REAL,    PARAMETER,  FIXED,      frontal_area,              1.8,     0.01,   NOLIM, "m2",     "Frontal area") \
    X(REAL,    PARAMETER,  FIXED,      drag_coefficient,          0.38,    0.0,    NOLIM, "1",      "Aerodynamic drag coefficient") \
    X(REAL,    PARAMETER,  FIXED,      air_density,               1.2,     0.0,    NOLIM, "kg/m3",  "Air density") \
    X(REAL,    PARAMETER,  FIXED,      rolling_resistance,        0.009,   0.0,    1.0,   "1",      "Rolling resistance coefficient") \
    X(REAL,    PARAMETER,  FIXED,      gravity,                   9.81,    0.0,    NOLIM, "m/s2",   "Acceleration due to gravity") \
    X(REAL,    PARAMETER,  FIXED,      vehicle_speed_init,        0.0,     -70.0,  70.0,  "m/s",    "Initial vehicle speed (clutch open)") \
    /* wheel and brake (fault targets F8 wheel inertia, F14 wheel radius: tunable, so that a \
       fault may strike mid-run) */ \
    X(REAL,    PARAMETER,  TUNABLE,    wheel_radius,              0.305,   0.05,   2.0,   "m",      "Wheel rolling radius") \
    X(REAL,    PARAMETER,  TUNABLE,    wheel_inertia,             3.6,     0.0,    NOLIM, "kg.m2",  "Inertia of the four wheels together") \
    X(REAL,    PARAMETER,  FIXED,      brake_torque_max,          3500.0,  0.0,    NOLIM, "N.m",    "Maximum friction brake torque at the wheels (eq. 22)") \
    /* transmission (Appendix A: two gears 1.86 and 1) */ \
    X(REAL,    PARAMETER,  FIXED,      final_drive_ratio,         4.0,     0.1,    NOLIM, "1",      "Final drive ratio") \
    X(REAL,    PARAMETER,  FIXED,      final_drive_efficiency,    0.97,    0.1,    1.0,   "1",      "Final drive efficiency") \
    X(REAL,    PARAMETER,  FIXED,      gear1_ratio,               1.86,    0.1,    NOLIM, "1",      "Gearbox ratio of gear 1") \
    X(REAL,    PARAMETER,  FIXED,      gear2_ratio,               1.0,     0.1,    NOLIM, "1",      "Gearbox ratio of gear 2") \
    X(REAL,    PARAMETER,  FIXED,      gear1_efficiency,          0.96,    0.1,    1.0,   "1",      "Gearbox efficiency in gear 1") \
    X(REAL,    PARAMETER,  FIXED,      gear2_efficiency,          0.98,    0.1,    1.0,   "1",      "Gearbox efficiency in gear 2") \
    X(REAL,    PARAMETER,  FIXED,      gearbox_spin_loss,         0.6,     0.0,    NOLIM, "N.m",    "Gearbox drag torque at the input shaft when turning") \
    X(REAL,    PARAMETER,  FIXED,      gearbox_inertia,           0.02,    0.0,    NOLIM, "kg.m2",  "Inertia of the gearbox input side") \
    X(REAL,    PARAMETER,  FIXED,      clutch_slip_torque_max,    250.0,   0.0,    NOLIM, "N.m",    "Maximum friction torque between the clutch plates (eq. 15)") \
    /* engine (Appendix A: 1.497 l, 57 kW) */ \
    X(REAL,    PARAMETER,  FIXED,      engine_inertia,            0.18,    0.001,  NOLIM, "kg.m2",  "Engine and flywheel inertia (clutch input side, eq. 14)") \
    X(REAL,    PARAMETER,  FIXED,      engine_idle_speed,         104.72,  0.0,    NOLIM, "rad/s",  "Engine idle speed") \
    X(REAL,    PARAMETER,  FIXED,      engine_max_speed,          576.0,   1.0,    NOLIM, "rad/s",  "Engine speed above which fuel is cut") \
    X(REAL,    PARAMETER,  FIXED,      accessory_power,           600.0,   0.0,    NOLIM, "W",      "Mechanical accessory load on the engine shaft") \
    X(REAL,    PARAMETER,  FIXED,      electrical_accessory_power, 300.0,  0.0,    NOLIM, "W",      "Electrical accessory load on the battery") \
    /* motor1 (Appendix A: PM, 25 kW continuous, 50 kW peak), on the gearbox input shaft */ \
    X(REAL,    PARAMETER,  FIXED,      motor1_cont_torque,        100.0,   1.0,    NOLIM, "N.m",    "Motor1 continuous torque below base speed") \
    X(REAL,    PARAMETER,  FIXED,      motor1_peak_torque,        200.0,   1.0,    NOLIM, "N.m",    "Motor1 peak torque below base speed") \
    X(REAL,    PARAMETER,  FIXED,      motor1_cont_power,         25000.0, 1.0,    NOLIM, "W",      "Motor1 continuous power") \
    X(REAL,    PARAMETER,  FIXED,      motor1_peak_power,         50000.0, 1.0,    NOLIM, "W",      "Motor1 peak power") \
    X(REAL,    PARAMETER,  FIXED,      motor1_max_speed,          680.7,   1.0,    NOLIM, "rad/s",  "Motor1 maximum speed") \
    X(REAL,    PARAMETER,  FIXED,      motor1_inertia,            0.035,   0.0,    NOLIM, "kg.m2",  "Motor1 rotor inertia") \
    X(REAL,    PARAMETER,  FIXED,      motor1_time_constant,      18.0,    0.01,   NOLIM, "s",      "Motor1 thermal time constant t_mot,max (eq. 12)") \
    /* motor2 (Appendix A: UQM PowerPhase PM, 55 kW continuous, 100 kW peak), on the axle */ \
    X(REAL,    PARAMETER,  FIXED,      motor2_cont_torque,        300.0,   1.0,    NOLIM, "N.m",    "Motor2 continuous torque below base speed") \
    X(REAL,    PARAMETER,  FIXED,      motor2_peak_torque,        550.0,   1.0,    NOLIM, "N.m",    "Motor2 peak torque below base speed") \
    X(REAL,    PARAMETER,  FIXED,      motor2_cont_power,         55000.0, 1.0,    NOLIM, "W",      "Motor2 continuous power") \
    X(REAL,    PARAMETER,  FIXED,      motor2_peak_power,         100000.0, 1.0,   NOLIM, "W",      "Motor2 peak power") \
    X(REAL,    PARAMETER,  FIXED,      motor2_max_speed,          523.6,   1.0,    NOLIM, "rad/s",  "Motor2 maximum speed") \
    X(REAL,    PARAMETER,  FIXED,      motor2_inertia,            0.07,    0.0,    NOLIM, "kg.m2",  "Motor2 rotor inertia") \
    X(REAL,    PARAMETER,  FIXED,      motor2_time_constant,      18.0,    0.01,   NOLIM, "s",      "Motor2 thermal time constant t_mot,max (eq. 12)") \
    X(REAL,    PARAMETER,  FIXED,      motor2_reduction_ratio,    3.5,     0.1,    NOLIM, "1",      "Reduction ratio from motor2 to the wheel axle") \
    X(REAL,    PARAMETER,  FIXED,      motor2_reduction_efficiency, 0.97,  0.1,    1.0,   "1",      "Efficiency of the motor2 reduction gear") \
    /* battery (Appendix A: SAFT Li-ion, 6 Ah, 75 cells; fault target F13 initial SOC) */ \
    X(INTEGER, PARAMETER,  FIXED,      battery_cells,             75,      1,      1000,  "",       "Number of cells in series") \
    X(REAL,    PARAMETER,  FIXED,      battery_capacity,          6.0,     0.01,   NOLIM, "A.h",    "Cell capacity at 25 degC") \
    X(REAL,    PARAMETER,  FIXED,      battery_soc_init,          0.6,     0.0,    1.0,   "1",      "Initial state of charge") \
    X(REAL,    PARAMETER,  FIXED,      battery_temperature_init,  298.15,  200.0,  400.0, "K",      "Initial battery temperature") \
    X(REAL,    PARAMETER,  FIXED,      ambient_temperature,       298.15,  200.0,  400.0, "K",      "Ambient (cooling air) temperature") \
    X(REAL,    PARAMETER,  FIXED,      battery_thermal_mass,      33000.0, 1.0,    NOLIM, "J/K",    "Heat capacity of the pack") \
    X(REAL,    PARAMETER,  FIXED,      battery_cooling,           15.0,    0.0,    NOLIM, "W/K",    "Heat transfer from the pack to the cooling air") \
    X(REAL,    PARAMETER,  FIXED,      battery_current_max,       250.0,   0.1,    NOLIM, "A",      "Largest charge or discharge current allowed") \
    X(REAL,    PARAMETER,  FIXED,      cell_voltage_min,          3.0,     0.0,    NOLIM, "V",      "Lowest allowed cell terminal voltage (discharge limit)") \
    X(REAL,    PARAMETER,  FIXED,      cell_voltage_max,          4.1,     0.0,    NOLIM, "V",      "Highest allowed cell terminal voltage (charge limit)") \
    /* solver */ \
    X(REAL,    PARAMETER,  FIXED,      substep,                   0.001,   1e-5,   0.1,   "s",      "Fixed internal integration step (below the communication step)") \
    /* inputs: actuator commands from the component control units */ \
    X(BOOLEAN, INPUT,      DISCRETE,   engine_on,                 0,       NOLIM,  NOLIM, "",       "Engine on command (engine ECU)") \
    X(REAL,    INPUT,      CONTINUOUS, engine_throttle,           0.0,     0.0,    1.0,   "1",      "Normalised engine throttle theta (engine ECU, eq. 13)") \
    X(REAL,    INPUT,      CONTINUOUS, clutch_cmd,                0.0,     0.0,    1.0,   "1",      "Normalised clutch command, 0 open, 1 locked (eq. 15)") \
    X(INTEGER, INPUT,      DISCRETE,   gear,                      1,       0,      2,     "",       "Engaged gear: 0 neutral, 1 or 2") \
    X(REAL,    INPUT,      CONTINUOUS, motor1_cmd,                0.0,     -1.0,   1.0,   "1",      "Motor1 command: fraction of the available torque, negative brakes (eq. 10)") \
    X(REAL,    INPUT,      CONTINUOUS, motor2_cmd,                0.0,     -1.0,   1.0,   "1",      "Motor2 command: fraction of the available torque, negative brakes (eq. 10)") \
    X(REAL,    INPUT,      CONTINUOUS, wheel_brake_cmd,           0.0,     0.0,    1.0,   "1",      "Normalised friction brake command (mechanical brake CU, eq. 22)") \
    X(REAL,    INPUT,      CONTINUOUS, road_grade,                0.0,     -0.35,  0.35,  "rad",    "Road grade angle, uphill positive (eq. 24)") \
    /* outputs: the physical monitored signals of Table 3 and what the controllers need */ \
    X(REAL,    OUTPUT,     CONTINUOUS, battery_soc,               0.0,     NOLIM,  NOLIM, "1",      "True battery state of charge (S1 is the BCU estimate)") \
    X(REAL,    OUTPUT,     CONTINUOUS, battery_temperature,       0.0,     NOLIM,  NOLIM, "K",      "Battery temperature (S6)") \
    X(REAL,    OUTPUT,     CONTINUOUS, battery_current,           0.0,     NOLIM,  NOLIM, "A",      "Battery current, discharge positive (S7)") \
    X(REAL,    OUTPUT,     CONTINUOUS, battery_voltage,           0.0,     NOLIM,  NOLIM, "V",      "Battery terminal voltage (eq. 6)") \
    X(REAL,    OUTPUT,     CONTINUOUS, battery_ocv,               0.0,     NOLIM,  NOLIM, "V",      "Battery open circuit voltage") \
    X(REAL,    OUTPUT,     CONTINUOUS, battery_loss_power,        0.0,     NOLIM,  NOLIM, "W",      "Heat generated in the internal resistance") \
    X(REAL,    OUTPUT,     CONTINUOUS, battery_power_discharge_max, 0.0,   NOLIM,  NOLIM, "W",      "Discharge power available at the minimum cell voltage") \
    X(REAL,    OUTPUT,     CONTINUOUS, battery_power_charge_max,  0.0,     NOLIM,  NOLIM, "W",      "Charge power accepted at the maximum cell voltage") \
    X(REAL,    OUTPUT,     CONTINUOUS, gearbox_speed,             0.0,     NOLIM,  NOLIM, "rad/s",  "Gearbox output shaft speed (S10)") \
    X(REAL,    OUTPUT,     CONTINUOUS, wheel_input_speed,         0.0,     NOLIM,  NOLIM, "rad/s",  "Axle speed at the wheel input (S11)") \
    X(REAL,    OUTPUT,     CONTINUOUS, wheel_output_speed,        0.0,     NOLIM,  NOLIM, "rad/s",  "Wheel speed (S12, eq. 20)") \
    X(REAL,    OUTPUT,     CONTINUOUS, wheel_torque,              0.0,     NOLIM,  NOLIM, "N.m",    "Wheel output torque after rolling and brake losses (S13, eq. 21)") \
    X(REAL,    OUTPUT,     CONTINUOUS, vehicle_speed,             0.0,     NOLIM,  NOLIM, "m/s",    "Vehicle linear speed (S14)") \
    X(REAL,    OUTPUT,     CONTINUOUS, motor1_speed,              0.0,     NOLIM,  NOLIM, "rad/s",  "Motor1 speed (S15)") \
    X(REAL,    OUTPUT,     CONTINUOUS, motor1_current,            0.0,     NOLIM,  NOLIM, "A",      "Motor1 DC current (S16, eq. 9)") \
    X(REAL,    OUTPUT,     CONTINUOUS, clutch_input_speed,        0.0,     NOLIM,  NOLIM, "rad/s",  "Clutch input (engine side) speed (S17)") \
    X(REAL,    OUTPUT,     CONTINUOUS, motor2_speed,              0.0,     NOLIM,  NOLIM, "rad/s",  "Motor2 speed (S20)") \
    X(REAL,    OUTPUT,     CONTINUOUS, motor2_current,            0.0,     NOLIM,  NOLIM, "A",      "Motor2 DC current (S21, eq. 9)") \
    X(REAL,    OUTPUT,     CONTINUOUS, engine_speed,              0.0,     NOLIM,  NOLIM, "rad/s",  "Engine speed (S22)") \
    X(REAL,    OUTPUT,     CONTINUOUS, clutch_output_speed,       0.0,     NOLIM,  NOLIM, "rad/s",  "Clutch output (gearbox input) speed (S23)") \
    X(REAL,    OUTPUT,     CONTINUOUS, accessory_torque,          0.0,     NOLIM,  NOLIM, "N.m",    "Mechanical accessory torque on the engine shaft (S24)") \
    X(REAL,    OUTPUT,     CONTINUOUS, engine_torque,             0.0,     NOLIM,  NOLIM, "N.m",    "Engine output torque (eq. 13)") \
    X(REAL,    OUTPUT,     CONTINUOUS, engine_torque_max,         0.0,     NOLIM,  NOLIM, "N.m",    "Wide-open-throttle torque at the current speed") \
    X(REAL,    OUTPUT,     CONTINUOUS, engine_torque_min,         0.0,     NOLIM,  NOLIM, "N.m",    "Closed-throttle torque at the current speed") \
    X(REAL,    OUTPUT,     CONTINUOUS, engine_fuel_rate,          0.0,     NOLIM,  NOLIM, "kg/s",   "Fuel mass flow") \
    X(REAL,    OUTPUT,     CONTINUOUS, clutch_torque,             0.0,     NOLIM,  NOLIM, "N.m",    "Clutch output torque (eq. 15)") \
    X(BOOLEAN, OUTPUT,     DISCRETE,   clutch_locked,             0,       NOLIM,  NOLIM, "",       "Clutch locked (no slip)") \
    X(REAL,    OUTPUT,     CONTINUOUS, motor1_torque,             0.0,     NOLIM,  NOLIM, "N.m",    "Motor1 output torque (eq. 10)") \
    X(REAL,    OUTPUT,     CONTINUOUS, motor1_torque_max,         0.0,     NOLIM,  NOLIM, "N.m",    "Motor1 propelling torque available now (mechanical and electrical limits)") \
    X(REAL,    OUTPUT,     CONTINUOUS, motor1_torque_min,         0.0,     NOLIM,  NOLIM, "N.m",    "Motor1 braking torque available now, negative") \
    X(REAL,    OUTPUT,     CONTINUOUS, motor1_heat_index,         0.0,     NOLIM,  NOLIM, "1",      "Motor1 heat index (eq. 12)") \
    X(REAL,    OUTPUT,     CONTINUOUS, motor2_torque,             0.0,     NOLIM,  NOLIM, "N.m",    "Motor2 output torque (eq. 10)") \
    X(REAL,    OUTPUT,     CONTINUOUS, motor2_torque_max,         0.0,     NOLIM,  NOLIM, "N.m",    "Motor2 propelling torque available now (mechanical and electrical limits)") \
    X(REAL,    OUTPUT,     CONTINUOUS, motor2_torque_min,         0.0,     NOLIM,  NOLIM, "N.m",    "Motor2 braking torque available now, negative") \
    X(REAL,    OUTPUT,     CONTINUOUS, motor2_heat_index,         0.0,     NOLIM,  NOLIM, "1",      "Motor2 heat index (eq. 12)") \
    X(REAL,    OUTPUT,     CONTINUOUS, brake_torque,              0.0,     NOLIM,  NOLIM, "N.m",    "Friction brake torque acting at the wheels") \
    X(REAL,    OUTPUT,     CONTINUOUS, vehicle_acceleration,      0.0,     NOLIM,  NOLIM, "m/s2",   "Vehicle acceleration") \
    X(REAL,    OUTPUT,     CONTINUOUS, distance,                  0.0,     NOLIM,  NOLIM, "m",      "Distance travelled")
/* clang-format on */

/* Internal states, integrated by model_substep. */
typedef struct {
    double v;      /* vehicle speed, m/s */
    double w_e;    /* clutch input (engine) speed while the clutch is not locked, rad/s */
    double w_gbi;  /* gearbox input speed, rad/s (a state of its own in neutral) */
    double soc;    /* state of charge */
    double temp;   /* battery temperature, K */
    double h1, h2; /* heat indices of motor1 and motor2 */
    double dist;   /* distance, m */
    int locked;    /* clutch locked */
} ModelState;

#define MODEL_SUBSTEP(d) ((d)->substep)

/* Warnings the model raises; the FMI layer logs each once when it first happens. */
#define MODEL_EVENTS(X)                                                                        \
    X(EV_BATTERY_OVERLOAD, "battery power demand exceeds what the cells can deliver; clamped") \
    X(EV_SOC_LIMIT, "state of charge left [0, 1]; clamped")                                     \
    X(EV_ENGINE_OVERSPEED, "engine above its maximum speed; fuel cut")                          \
    X(EV_MOTOR_OVERSPEED, "a motor above its maximum speed; no torque available")

#endif
