/* masndo_ode.h: the fixed interface between masndo's generic FMI 2.0
   runtime for ordinary differential equations (masndo_ode_fmu.c) and the
   code generated per FMU by masndo.fmu.protocol_codegen (ode.c and
   ode_config.h): a controller or a whole closed loop,

       dx/dt = f(t, x, u; p),    y = g(t, x, u; p).

   ode_config.h defines
     ODE_IDENTIFIER, ODE_NAME, ODE_GUID    string literals
     ODE_NU, ODE_NX, ODE_NY, ODE_NP        inputs, states, outputs, parameters
     ODE_CS_STEP_DEFAULT                   default RK4 sub-step (s)
   Value references are contiguous, one block per kind, in this order:
     inputs u        ODE_VR_U  = 0
     states x        ODE_VR_X  = ODE_NU
     derivatives     ODE_VR_DX = ODE_VR_X + ODE_NX   (der(x), calculated)
     outputs y       ODE_VR_Y  = ODE_VR_DX + ODE_NX  (calculated)
     parameters p    ODE_VR_P  = ODE_VR_Y + ODE_NY   (fixed)
     cs_step         ODE_VR_CS_STEP = ODE_VR_P + ODE_NP
     ODE_NR = ODE_VR_CS_STEP + 1 Real variables.
   ode.c defines the tables and the function below. */
#ifndef MASNDO_ODE_H
#define MASNDO_ODE_H

#include "ode_config.h"

#define ODE_VR_U 0
#define ODE_VR_X (ODE_VR_U + ODE_NU)
#define ODE_VR_DX (ODE_VR_X + ODE_NX)
#define ODE_VR_Y (ODE_VR_DX + ODE_NX)
#define ODE_VR_P (ODE_VR_Y + ODE_NY)
#define ODE_VR_CS_STEP (ODE_VR_P + ODE_NP)
#define ODE_NR (ODE_VR_CS_STEP + 1)

#if defined(__GNUC__) && !defined(_WIN32)
#define ODE_INTERNAL __attribute__((visibility("hidden")))
#else
#define ODE_INTERNAL
#endif

/* every Real variable's name (for messages) and start value, by value
   reference (calculated variables: 0) */
ODE_INTERNAL extern const char *const ode_names[ODE_NR];
ODE_INTERNAL extern const double ode_start[ODE_NR];

/* at fmi2ExitInitializationMode: the computed start values (states of
   initial approx) from t, the other states, u and p, written to x[k] for
   every such state k with given[k] == 0 (given: set by the importer) */
ODE_INTERNAL void ode_initial(double t, double *x, const double *u,
                              const double *p, const unsigned char *given);

/* dx = f(t, x, u; p) (ODE_NX entries) and y = g(t, x, u; p) (ODE_NY) */
ODE_INTERNAL void ode_eval(double t, const double *x, const double *u,
                           const double *p, double *dx, double *y);

#endif
