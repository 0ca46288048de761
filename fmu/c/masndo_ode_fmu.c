/* masndo_ode_fmu.c: the generic FMI 2.0 runtime (Model Exchange and
   Co-Simulation) of masndo's controller and network FMUs: an ODE with
   time, dx/dt = f(t, x, u; p), y = g(t, x, u; p), no events.

   Everything about the system comes through masndo_ode.h (sizes, value
   references, names, start values, ode_eval), implemented by the
   generated ode.c / ode_config.h.  Needs only libc and libm.

   Real variables live in one array r[] indexed by value reference: inputs
   u (continuous, set by the importer), states x (local; initial exact,
   or approx for those ode_initial computes at fmi2ExitInitializationMode
   from the parameters and the other states and inputs unless the importer
   set them), der(x) and the outputs y
   (calculated lazily after a change of time, input, state or parameter),
   parameters (fixed: set before fmi2ExitInitializationMode) and cs_step.

   Co-Simulation integrates with the classical fixed-step RK4 method of
   sub-step cs_step, inputs held over the communication step; the last
   sub-step is shortened to land exactly on the communication point.

   Every call is checked against the FMI 2.0 state machine; a call in the
   wrong state, an unknown value reference, a NULL argument or a non-finite
   value returns fmi2Error and logs why (category logStatusError), after
   which the instance is in the error state. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "masndo_ode.h"

#define NX ODE_NX
#define NU ODE_NU
#define NR ODE_NR
#define NX_ALLOC (NX > 0 ? NX : 1)

enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INIT = 1 << 1,
    ST_EVENT = 1 << 2,
    ST_CONT = 1 << 3,
    ST_STEP_COMPLETE = 1 << 4,
    ST_TERMINATED = 1 << 5,
    ST_ERROR = 1 << 6
};
#define ST_ANY 0x7f
#define MASK_GET (ST_INIT | ST_EVENT | ST_CONT | ST_STEP_COMPLETE \
                  | ST_TERMINATED | ST_ERROR)
#define MASK_SET (ST_INSTANTIATED | ST_INIT | ST_EVENT | ST_CONT \
                  | ST_STEP_COMPLETE)

enum { CAT_ERROR, CAT_WARNING, CAT_CALLS, NCAT };
static const char *const CATEGORY[NCAT] = {
    "logStatusError", "logStatusWarning", "logCalls"};

#define STATE_MAGIC 0x6d61736fu

typedef enum { K_U, K_X, K_DX, K_Y, K_P, K_CS_STEP, K_NONE } Kind;

static Kind kind_of(fmi2ValueReference ref)
{
    const long vr = (long)ref;
    if (vr < 0 || vr >= NR) return K_NONE;
    if (vr < ODE_VR_X) return K_U;
    if (vr < ODE_VR_DX) return K_X;
    if (vr < ODE_VR_Y) return K_DX;
    if (vr < ODE_VR_P) return K_Y;
    if (vr < ODE_VR_CS_STEP) return K_P;
    return K_CS_STEP;
}

typedef struct {
    unsigned magic;
    unsigned long guid_hash;
    int state;
    double time;
    double r[NR];
    /* the states set through fmi2SetReal before initialization: their
       start is kept, the others' are computed by ode_initial */
    unsigned char given[NX_ALLOC];
} Snapshot;

typedef struct {
    Snapshot s;
    fmi2Type type;
    char *name;
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocate;
    fmi2CallbackFreeMemory release;
    fmi2ComponentEnvironment env;
    int log_on[NCAT];
    int dirty;
    double k1[NX_ALLOC], k2[NX_ALLOC], k3[NX_ALLOC], k4[NX_ALLOC];
    double xt[NX_ALLOC], ys[ODE_NY > 0 ? ODE_NY : 1];
} Instance;

static void logf_(Instance *c, fmi2Status status, int cat,
                  const char *fmt, ...)
{
    char msg[1024];
    va_list ap;
    if (!c || !c->logger || !c->log_on[cat])
        return;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    c->logger(c->env, c->name, status, CATEGORY[cat], "%s", msg);
}

static fmi2Status fail(Instance *c, const char *fmt, ...)
{
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (c->logger && c->log_on[CAT_ERROR])
        c->logger(c->env, c->name, fmi2Error, CATEGORY[CAT_ERROR], "%s",
                  msg);
    c->s.state = ST_ERROR;
    return fmi2Error;
}

static const char *state_name(int st)
{
    switch (st) {
    case ST_INSTANTIATED: return "Instantiated";
    case ST_INIT: return "Initialization Mode";
    case ST_EVENT: return "Event Mode";
    case ST_CONT: return "Continuous-Time Mode";
    case ST_STEP_COMPLETE: return "Step Complete (initialized)";
    case ST_TERMINATED: return "Terminated";
    case ST_ERROR: return "Error";
    default: return "unknown";
    }
}

static void mask_names(int mask, char *buf, size_t n)
{
    int st, first = 1;
    buf[0] = '\0';
    for (st = 1; st <= ST_ERROR; st <<= 1) {
        if (mask & st) {
            size_t len = strlen(buf);
            snprintf(buf + len, n - len, "%s%s", first ? "" : ", ",
                     state_name(st));
            first = 0;
        }
    }
}

static const char *vr_name(fmi2ValueReference vr)
{
    return kind_of(vr) == K_NONE ? "<undefined>" : ode_names[vr];
}

static fmi2Status enter(Instance *c, const char *fn, int mask)
{
    char allowed[256];
    if (!c)
        return fmi2Error;
    if (!(c->s.state & mask)) {
        int was = c->s.state;
        mask_names(mask, allowed, sizeof allowed);
        return fail(c, "%s: not allowed in state %s (allowed in: %s)", fn,
                    state_name(was), allowed);
    }
    logf_(c, fmi2OK, CAT_CALLS, "%s", fn);
    return fmi2OK;
}

static fmi2Status need_type(Instance *c, const char *fn, fmi2Type type)
{
    if (!c)
        return fmi2Error;
    if (c->type != type)
        return fail(c, "%s is a %s function; this instance was "
                    "instantiated for %s", fn,
                    type == fmi2ModelExchange ? "Model Exchange"
                                              : "Co-Simulation",
                    c->type == fmi2ModelExchange ? "Model Exchange"
                                                 : "Co-Simulation");
    return fmi2OK;
}

#define ENTER(fn, mask) do { \
        fmi2Status st_ = enter(c, fn, mask); \
        if (st_ != fmi2OK) return st_; } while (0)
#define NEED_TYPE(fn, type) do { \
        if (need_type(c, fn, type) != fmi2OK) return fmi2Error; } while (0)
#define NEED_PTR(fn, ptr, n) do { \
        if ((n) > 0 && !(ptr)) \
            return fail(c, "%s: argument `%s` is NULL", fn, #ptr); \
    } while (0)

static double *X(Instance *c) { return c->s.r + ODE_VR_X; }
static double *U(Instance *c) { return c->s.r + ODE_VR_U; }
static double *P(Instance *c) { return c->s.r + ODE_VR_P; }

static unsigned long guid_hash(void)
{
    unsigned long h = 2166136261ul;
    const char *p;
    for (p = ODE_GUID; *p; p++)
        h = ((h ^ (unsigned char)*p) * 16777619ul) & 0xfffffffful;
    return h;
}

static void set_start_values(Instance *c)
{
    c->s.magic = STATE_MAGIC;
    c->s.guid_hash = guid_hash();
    c->s.time = 0.0;
    memcpy(c->s.r, ode_start, sizeof c->s.r);
    memset(c->s.given, 0, sizeof c->s.given);
    c->s.r[ODE_VR_CS_STEP] = ODE_CS_STEP_DEFAULT;
    c->dirty = 1;
}

/* Recompute der(x) and y if needed; fmi2Error if they are not finite. */
static fmi2Status update(Instance *c, const char *fn)
{
    int i;
    if (!c->dirty)
        return fmi2OK;
    ode_eval(c->s.time, X(c), U(c), P(c), c->s.r + ODE_VR_DX,
             c->s.r + ODE_VR_Y);
    c->dirty = 0;
    for (i = ODE_VR_DX; i < ODE_VR_P; i++)
        if (!isfinite(c->s.r[i]))
            return fail(c, "%s: %s = %g at t = %g is not finite; check the "
                        "parameters (a zero divisor, e.g. an agent with no "
                        "neighbour and no pinning?) and the states", fn,
                        ode_names[i], c->s.r[i], c->s.time);
    return fmi2OK;
}

static fmi2Status check_vrs(Instance *c, const char *fn,
                            const fmi2ValueReference vr[], size_t nvr)
{
    size_t i;
    for (i = 0; i < nvr; i++)
        if (kind_of(vr[i]) == K_NONE)
            return fail(c, "%s: value reference %u is not a Real variable "
                        "of this FMU (valid: 0..%u, see "
                        "modelDescription.xml)", fn, (unsigned)vr[i],
                        (unsigned)(NR - 1));
    return fmi2OK;
}

static fmi2Status no_variables(Instance *c, const char *fn, const char *type,
                               size_t nvr)
{
    if (nvr > 0)
        return fail(c, "%s: this FMU has no %s variables (%u value "
                    "references given)", fn, type, (unsigned)nvr);
    return fmi2OK;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn,
                               size_t nCategories,
                               const fmi2String categories[])
{
    Instance *c = (Instance *)comp;
    size_t i;
    int k;
    ENTER("fmi2SetDebugLogging", ST_ANY);
    NEED_PTR("fmi2SetDebugLogging", categories, nCategories);
    if (nCategories == 0) {
        for (k = 0; k < NCAT; k++)
            c->log_on[k] = loggingOn ? 1 : 0;
        return fmi2OK;
    }
    for (i = 0; i < nCategories; i++) {
        int found = 0;
        for (k = 0; k < NCAT; k++) {
            if (categories[i] && strcmp(categories[i], CATEGORY[k]) == 0) {
                c->log_on[k] = loggingOn ? 1 : 0;
                found = 1;
            }
        }
        if (!found)
            return fail(c, "fmi2SetDebugLogging: unknown log category "
                        "\"%s\"; the categories are logStatusError, "
                        "logStatusWarning and logCalls",
                        categories[i] ? categories[i] : "(null)");
    }
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                              fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Instance *c;
    fmi2CallbackLogger logger = functions ? functions->logger : NULL;
    fmi2ComponentEnvironment env =
        functions ? functions->componentEnvironment : NULL;
    const char *name = instanceName ? instanceName : "?";
    (void)fmuResourceLocation;
    (void)visible;
    if (!instanceName || !instanceName[0]) {
        if (logger)
            logger(env, name, fmi2Error, CATEGORY[CAT_ERROR], "%s",
                   "fmi2Instantiate: instanceName must be a non-empty "
                   "string");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, ODE_GUID) != 0) {
        if (logger)
            logger(env, name, fmi2Error, CATEGORY[CAT_ERROR],
                   "fmi2Instantiate: GUID %s does not match this binary's "
                   "%s; use the modelDescription.xml shipped with it",
                   fmuGUID ? fmuGUID : "(null)", ODE_GUID);
        return NULL;
    }
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        if (logger)
            logger(env, name, fmi2Error, CATEGORY[CAT_ERROR],
                   "fmi2Instantiate: fmuType %d is neither fmi2ModelExchange"
                   " nor fmi2CoSimulation", (int)fmuType);
        return NULL;
    }
    if (functions && functions->allocateMemory && functions->freeMemory)
        c = (Instance *)functions->allocateMemory(1, sizeof(Instance));
    else
        c = (Instance *)calloc(1, sizeof(Instance));
    if (!c) {
        if (logger)
            logger(env, name, fmi2Error, CATEGORY[CAT_ERROR], "%s",
                   "fmi2Instantiate: out of memory");
        return NULL;
    }
    memset(c, 0, sizeof(Instance));
    if (functions && functions->allocateMemory && functions->freeMemory) {
        c->allocate = functions->allocateMemory;
        c->release = functions->freeMemory;
    }
    c->name = c->allocate ? (char *)c->allocate(strlen(instanceName) + 1, 1)
                          : (char *)calloc(strlen(instanceName) + 1, 1);
    if (!c->name) {
        if (c->release) c->release(c); else free(c);
        return NULL;
    }
    strcpy(c->name, instanceName);
    c->logger = logger;
    c->env = env;
    c->type = fmuType;
    c->log_on[CAT_ERROR] = 1;
    c->log_on[CAT_WARNING] = 1;
    c->log_on[CAT_CALLS] = loggingOn ? 1 : 0;
    set_start_values(c);
    c->s.state = ST_INSTANTIATED;
    logf_(c, fmi2OK, CAT_CALLS, "fmi2Instantiate: %s (%s, %s)",
          ODE_IDENTIFIER,
          fmuType == fmi2ModelExchange ? "Model Exchange" : "Co-Simulation",
          ODE_NAME);
    return c;
}

void fmi2FreeInstance(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    if (!c)
        return;
    logf_(c, fmi2OK, CAT_CALLS, "fmi2FreeInstance");
    if (c->release) {
        c->release(c->name);
        c->release(c);
    } else {
        free(c->name);
        free(c);
    }
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *c = (Instance *)comp;
    (void)toleranceDefined;
    (void)tolerance;
    ENTER("fmi2SetupExperiment", ST_INSTANTIATED);
    if (!isfinite(startTime))
        return fail(c, "fmi2SetupExperiment: startTime = %g is not finite",
                    startTime);
    if (stopTimeDefined && !(stopTime >= startTime))
        return fail(c, "fmi2SetupExperiment: stopTime = %g is before "
                    "startTime = %g", stopTime, startTime);
    c->s.time = startTime;
    c->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    ENTER("fmi2EnterInitializationMode", ST_INSTANTIATED);
    c->s.state = ST_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    fmi2Status st;
    int i;
    ENTER("fmi2ExitInitializationMode", ST_INIT);
    ode_initial(c->s.time, X(c), U(c), P(c), c->s.given);
    for (i = 0; i < NX; i++)
        if (!isfinite(X(c)[i]))
            return fail(c, "fmi2ExitInitializationMode: the start value of "
                        "%s = %g is not finite; check the parameters and "
                        "the inputs it is computed from", ode_names[ODE_VR_X
                        + i], X(c)[i]);
    c->dirty = 1;
    st = update(c, "fmi2ExitInitializationMode");
    if (st != fmi2OK)
        return st;
    c->s.state = c->type == fmi2ModelExchange ? ST_EVENT : ST_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    ENTER("fmi2Terminate", ST_EVENT | ST_CONT | ST_STEP_COMPLETE);
    c->s.state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    ENTER("fmi2Reset", ST_ANY);
    set_start_values(c);
    c->s.state = ST_INSTANTIATED;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[],
                       size_t nvr, fmi2Real value[])
{
    Instance *c = (Instance *)comp;
    size_t i;
    ENTER("fmi2GetReal", MASK_GET);
    NEED_PTR("fmi2GetReal", vr, nvr);
    NEED_PTR("fmi2GetReal", value, nvr);
    if (check_vrs(c, "fmi2GetReal", vr, nvr) != fmi2OK)
        return fmi2Error;
    for (i = 0; i < nvr; i++) {
        Kind k = kind_of(vr[i]);
        if ((k == K_DX || k == K_Y) && c->s.state != ST_ERROR) {
            fmi2Status st = update(c, "fmi2GetReal");
            if (st != fmi2OK)
                return st;
        }
        value[i] = c->s.r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[],
                       size_t nvr, const fmi2Real value[])
{
    Instance *c = (Instance *)comp;
    size_t i;
    const int before_init = ST_INSTANTIATED | ST_INIT;
    ENTER("fmi2SetReal", MASK_SET);
    NEED_PTR("fmi2SetReal", vr, nvr);
    NEED_PTR("fmi2SetReal", value, nvr);
    if (check_vrs(c, "fmi2SetReal", vr, nvr) != fmi2OK)
        return fmi2Error;
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference v = vr[i];
        Kind k = kind_of(v);
        const char *name = vr_name(v);
        if (k == K_DX || k == K_Y)
            return fail(c, "fmi2SetReal: %s is calculated by the FMU and "
                        "cannot be set", name);
        if (k == K_X && !(c->s.state & before_init))
            return fail(c, "fmi2SetReal: the state %s can be set only before"
                        " fmi2ExitInitializationMode (its start value); in "
                        "Model Exchange use fmi2SetContinuousStates", name);
        if ((k == K_P || k == K_CS_STEP) && !(c->s.state & before_init))
            return fail(c, "fmi2SetReal: %s is a parameter of variability "
                        "fixed; set it before fmi2ExitInitializationMode",
                        name);
        if (!isfinite(value[i]))
            return fail(c, "fmi2SetReal: %s = %g is not finite", name,
                        value[i]);
        if (k == K_CS_STEP && !(value[i] > 0.0))
            return fail(c, "fmi2SetReal: cs_step = %g must be > 0 (the RK4 "
                        "sub-step in seconds, default %g)", value[i],
                        ODE_CS_STEP_DEFAULT);
    }
    for (i = 0; i < nvr; i++) {
        c->s.r[vr[i]] = value[i];
        if (kind_of(vr[i]) == K_X)
            c->s.given[vr[i] - ODE_VR_X] = 1;
    }
    if (nvr > 0)
        c->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[],
                          size_t nvr, fmi2Integer value[])
{
    Instance *c = (Instance *)comp;
    (void)vr;
    (void)value;
    ENTER("fmi2GetInteger", MASK_GET);
    return no_variables(c, "fmi2GetInteger", "Integer", nvr);
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[],
                          size_t nvr, fmi2Boolean value[])
{
    Instance *c = (Instance *)comp;
    (void)vr;
    (void)value;
    ENTER("fmi2GetBoolean", MASK_GET);
    return no_variables(c, "fmi2GetBoolean", "Boolean", nvr);
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[],
                         size_t nvr, fmi2String value[])
{
    Instance *c = (Instance *)comp;
    (void)vr;
    (void)value;
    ENTER("fmi2GetString", MASK_GET);
    return no_variables(c, "fmi2GetString", "String", nvr);
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[],
                          size_t nvr, const fmi2Integer value[])
{
    Instance *c = (Instance *)comp;
    (void)vr;
    (void)value;
    ENTER("fmi2SetInteger", MASK_SET);
    return no_variables(c, "fmi2SetInteger", "Integer", nvr);
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[],
                          size_t nvr, const fmi2Boolean value[])
{
    Instance *c = (Instance *)comp;
    (void)vr;
    (void)value;
    ENTER("fmi2SetBoolean", MASK_SET);
    return no_variables(c, "fmi2SetBoolean", "Boolean", nvr);
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[],
                         size_t nvr, const fmi2String value[])
{
    Instance *c = (Instance *)comp;
    (void)vr;
    (void)value;
    ENTER("fmi2SetString", MASK_SET);
    return no_variables(c, "fmi2SetString", "String", nvr);
}

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    Instance *c = (Instance *)comp;
    Snapshot *snap;
    ENTER("fmi2GetFMUstate", ST_ANY);
    NEED_PTR("fmi2GetFMUstate", FMUstate, 1);
    snap = (Snapshot *)*FMUstate;
    if (snap && (snap->magic != STATE_MAGIC
                 || snap->guid_hash != guid_hash()))
        return fail(c, "fmi2GetFMUstate: *FMUstate is neither NULL nor a "
                    "state returned by this FMU");
    if (!snap) {
        snap = c->allocate ? (Snapshot *)c->allocate(1, sizeof(Snapshot))
                           : (Snapshot *)calloc(1, sizeof(Snapshot));
        if (!snap)
            return fail(c, "fmi2GetFMUstate: out of memory");
    }
    memcpy(snap, &c->s, sizeof(Snapshot));
    *FMUstate = snap;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate)
{
    Instance *c = (Instance *)comp;
    const Snapshot *snap = (const Snapshot *)FMUstate;
    ENTER("fmi2SetFMUstate", ST_ANY);
    NEED_PTR("fmi2SetFMUstate", FMUstate, 1);
    if (snap->magic != STATE_MAGIC || snap->guid_hash != guid_hash())
        return fail(c, "fmi2SetFMUstate: not a state returned by "
                    "fmi2GetFMUstate of this FMU (GUID %s)", ODE_GUID);
    memcpy(&c->s, snap, sizeof(Snapshot));
    c->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    Instance *c = (Instance *)comp;
    ENTER("fmi2FreeFMUstate", ST_ANY);
    if (!FMUstate || !*FMUstate)
        return fmi2OK;
    ((Snapshot *)*FMUstate)->magic = 0;
    if (c->release)
        c->release(*FMUstate);
    else
        free(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp,
                                      fmi2FMUstate FMUstate, size_t *size)
{
    Instance *c = (Instance *)comp;
    (void)FMUstate;
    (void)size;
    ENTER("fmi2SerializedFMUstateSize", ST_ANY);
    return fail(c, "fmi2SerializedFMUstateSize: not supported "
                "(canSerializeFMUstate=\"false\")");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    Instance *c = (Instance *)comp;
    (void)FMUstate;
    (void)serializedState;
    (void)size;
    ENTER("fmi2SerializeFMUstate", ST_ANY);
    return fail(c, "fmi2SerializeFMUstate: not supported "
                "(canSerializeFMUstate=\"false\")");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp,
                                   const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    Instance *c = (Instance *)comp;
    (void)serializedState;
    (void)size;
    (void)FMUstate;
    ENTER("fmi2DeSerializeFMUstate", ST_ANY);
    return fail(c, "fmi2DeSerializeFMUstate: not supported "
                "(canSerializeFMUstate=\"false\")");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp,
        const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
        const fmi2ValueReference vKnown_ref[], size_t nKnown,
        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    Instance *c = (Instance *)comp;
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    ENTER("fmi2GetDirectionalDerivative", ST_ANY);
    return fail(c, "fmi2GetDirectionalDerivative: not supported "
                "(providesDirectionalDerivative=\"false\")");
}

/* -- Model Exchange ------------------------------------------------------- */

fmi2Status fmi2EnterEventMode(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    NEED_TYPE("fmi2EnterEventMode", fmi2ModelExchange);
    ENTER("fmi2EnterEventMode", ST_EVENT | ST_CONT);
    c->s.state = ST_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component comp, fmi2EventInfo *info)
{
    Instance *c = (Instance *)comp;
    NEED_TYPE("fmi2NewDiscreteStates", fmi2ModelExchange);
    ENTER("fmi2NewDiscreteStates", ST_EVENT);
    NEED_PTR("fmi2NewDiscreteStates", info, 1);
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    NEED_TYPE("fmi2EnterContinuousTimeMode", fmi2ModelExchange);
    ENTER("fmi2EnterContinuousTimeMode", ST_EVENT);
    c->s.state = ST_CONT;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component comp,
        fmi2Boolean noSetFMUStatePriorToCurrentPoint,
        fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    Instance *c = (Instance *)comp;
    (void)noSetFMUStatePriorToCurrentPoint;
    NEED_TYPE("fmi2CompletedIntegratorStep", fmi2ModelExchange);
    ENTER("fmi2CompletedIntegratorStep", ST_CONT);
    NEED_PTR("fmi2CompletedIntegratorStep", enterEventMode, 1);
    NEED_PTR("fmi2CompletedIntegratorStep", terminateSimulation, 1);
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component comp, fmi2Real time)
{
    Instance *c = (Instance *)comp;
    NEED_TYPE("fmi2SetTime", fmi2ModelExchange);
    ENTER("fmi2SetTime", ST_EVENT | ST_CONT);
    if (!isfinite(time))
        return fail(c, "fmi2SetTime: time = %g is not finite", time);
    if (time != c->s.time)
        c->dirty = 1;           /* the leader and disturbances depend on t */
    c->s.time = time;
    return fmi2OK;
}

static fmi2Status check_nx(Instance *c, const char *fn, size_t nx)
{
    if (nx != NX)
        return fail(c, "%s: nx = %u, but this FMU has %u continuous states",
                    fn, (unsigned)nx, (unsigned)NX);
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component comp, const fmi2Real x[],
                                   size_t nx)
{
    Instance *c = (Instance *)comp;
    size_t i;
    NEED_TYPE("fmi2SetContinuousStates", fmi2ModelExchange);
    ENTER("fmi2SetContinuousStates", ST_CONT);
    if (check_nx(c, "fmi2SetContinuousStates", nx) != fmi2OK)
        return fmi2Error;
    NEED_PTR("fmi2SetContinuousStates", x, nx);
    for (i = 0; i < nx; i++)
        if (!isfinite(x[i]))
            return fail(c, "fmi2SetContinuousStates: %s = %g is not "
                        "finite", ode_names[ODE_VR_X + i], x[i]);
    memcpy(X(c), x, nx * sizeof(double));
    c->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component comp, fmi2Real derivatives[],
                              size_t nx)
{
    Instance *c = (Instance *)comp;
    fmi2Status st;
    NEED_TYPE("fmi2GetDerivatives", fmi2ModelExchange);
    ENTER("fmi2GetDerivatives", ST_EVENT | ST_CONT | ST_TERMINATED
          | ST_ERROR);
    if (check_nx(c, "fmi2GetDerivatives", nx) != fmi2OK)
        return fmi2Error;
    NEED_PTR("fmi2GetDerivatives", derivatives, nx);
    if (c->s.state != ST_ERROR) {
        st = update(c, "fmi2GetDerivatives");
        if (st != fmi2OK)
            return st;
    }
    memcpy(derivatives, c->s.r + ODE_VR_DX, nx * sizeof(double));
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component comp,
                                  fmi2Real eventIndicators[], size_t ni)
{
    Instance *c = (Instance *)comp;
    (void)eventIndicators;
    NEED_TYPE("fmi2GetEventIndicators", fmi2ModelExchange);
    ENTER("fmi2GetEventIndicators", ST_INIT | ST_EVENT | ST_CONT
          | ST_TERMINATED | ST_ERROR);
    if (ni != 0)
        return fail(c, "fmi2GetEventIndicators: ni = %u, but this FMU has "
                    "no event indicators", (unsigned)ni);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component comp, fmi2Real x[],
                                   size_t nx)
{
    Instance *c = (Instance *)comp;
    NEED_TYPE("fmi2GetContinuousStates", fmi2ModelExchange);
    ENTER("fmi2GetContinuousStates", ST_INIT | ST_EVENT | ST_CONT
          | ST_TERMINATED | ST_ERROR);
    if (check_nx(c, "fmi2GetContinuousStates", nx) != fmi2OK)
        return fmi2Error;
    NEED_PTR("fmi2GetContinuousStates", x, nx);
    memcpy(x, X(c), nx * sizeof(double));
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component comp,
                                             fmi2Real x_nominal[], size_t nx)
{
    Instance *c = (Instance *)comp;
    size_t i;
    NEED_TYPE("fmi2GetNominalsOfContinuousStates", fmi2ModelExchange);
    ENTER("fmi2GetNominalsOfContinuousStates", ST_INSTANTIATED | ST_EVENT
          | ST_CONT | ST_TERMINATED | ST_ERROR);
    if (check_nx(c, "fmi2GetNominalsOfContinuousStates", nx) != fmi2OK)
        return fmi2Error;
    NEED_PTR("fmi2GetNominalsOfContinuousStates", x_nominal, nx);
    for (i = 0; i < nx; i++)
        x_nominal[i] = 1.0;
    return fmi2OK;
}

/* -- Co-Simulation -------------------------------------------------------- */

/* One classical RK4 step of size h from time t, inputs held. */
static void rk4_step(Instance *c, double t, double h)
{
    double *x = X(c);
    const double *u = U(c), *p = P(c);
    int i;
    ode_eval(t, x, u, p, c->k1, c->ys);
    for (i = 0; i < NX; i++) c->xt[i] = x[i] + 0.5 * h * c->k1[i];
    ode_eval(t + 0.5 * h, c->xt, u, p, c->k2, c->ys);
    for (i = 0; i < NX; i++) c->xt[i] = x[i] + 0.5 * h * c->k2[i];
    ode_eval(t + 0.5 * h, c->xt, u, p, c->k3, c->ys);
    for (i = 0; i < NX; i++) c->xt[i] = x[i] + h * c->k3[i];
    ode_eval(t + h, c->xt, u, p, c->k4, c->ys);
    for (i = 0; i < NX; i++)
        x[i] += h / 6.0 * (c->k1[i] + 2.0 * c->k2[i] + 2.0 * c->k3[i]
                           + c->k4[i]);
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Instance *c = (Instance *)comp;
    const double t0 = currentCommunicationPoint;
    const double H = communicationStepSize;
    double h, t;
    long k;
    int i;
    (void)noSetFMUStatePriorToCurrentPoint;
    NEED_TYPE("fmi2DoStep", fmi2CoSimulation);
    ENTER("fmi2DoStep", ST_STEP_COMPLETE);
    h = c->s.r[ODE_VR_CS_STEP];
    if (!isfinite(H) || H < 0.0)
        return fail(c, "fmi2DoStep: communicationStepSize = %g must be "
                    "finite and >= 0", H);
    if (!isfinite(t0) || fabs(t0 - c->s.time) > 1e-9 * fmax(1.0,
                                                            fabs(c->s.time)))
        return fail(c, "fmi2DoStep: currentCommunicationPoint = %.17g is not"
                    " the FMU's time %.17g (to step from an earlier time, "
                    "restore a state with fmi2SetFMUstate)", t0,
                    c->s.time);
    logf_(c, fmi2OK, CAT_CALLS, "fmi2DoStep: t = %g, H = %g, cs_step = %g",
          t0, H, h);
    t = t0;
    for (k = 1; ; k++) {
        double remaining = (t0 + H) - t;
        if (remaining <= 0.0)
            break;
        if (remaining <= h * (1.0 + 1e-10)) {
            rk4_step(c, t, remaining);
            break;
        }
        rk4_step(c, t, h);
        t = t0 + (double)k * h;
    }
    c->s.time = t0 + H;
    c->dirty = 1;
    for (i = 0; i < NX; i++)
        if (!isfinite(X(c)[i]))
            return fail(c, "fmi2DoStep: the state %s is not finite at t = "
                        "%g; reduce cs_step (now %g s) or check the "
                        "parameters and inputs", ode_names[ODE_VR_X + i],
                        c->s.time, h);
    return update(c, "fmi2DoStep");
}

fmi2Status fmi2CancelStep(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    NEED_TYPE("fmi2CancelStep", fmi2CoSimulation);
    ENTER("fmi2CancelStep", ST_ANY);
    return fail(c, "fmi2CancelStep: fmi2DoStep never returns fmi2Pending "
                "here, so there is no step to cancel");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp,
        const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[],
        const fmi2Real value[])
{
    Instance *c = (Instance *)comp;
    (void)vr;
    (void)order;
    (void)value;
    NEED_TYPE("fmi2SetRealInputDerivatives", fmi2CoSimulation);
    ENTER("fmi2SetRealInputDerivatives", ST_INSTANTIATED | ST_INIT
          | ST_STEP_COMPLETE);
    if (nvr == 0)
        return fmi2OK;
    return fail(c, "fmi2SetRealInputDerivatives: not supported "
                "(canInterpolateInputs=\"false\"; inputs are held over a "
                "communication step)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp,
        const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[],
        fmi2Real value[])
{
    Instance *c = (Instance *)comp;
    (void)vr;
    (void)order;
    (void)value;
    NEED_TYPE("fmi2GetRealOutputDerivatives", fmi2CoSimulation);
    ENTER("fmi2GetRealOutputDerivatives", ST_STEP_COMPLETE | ST_TERMINATED
          | ST_ERROR);
    if (nvr == 0)
        return fmi2OK;
    return fail(c, "fmi2GetRealOutputDerivatives: not supported "
                "(maxOutputDerivativeOrder=\"0\")");
}

#define MASK_STATUS (ST_STEP_COMPLETE | ST_TERMINATED)

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s,
                         fmi2Status *value)
{
    Instance *c = (Instance *)comp;
    NEED_TYPE("fmi2GetStatus", fmi2CoSimulation);
    ENTER("fmi2GetStatus", MASK_STATUS);
    NEED_PTR("fmi2GetStatus", value, 1);
    if (s == fmi2DoStepStatus) {
        *value = fmi2OK;
        return fmi2OK;
    }
    logf_(c, fmi2Discard, CAT_WARNING, "fmi2GetStatus: status kind %d is "
          "not available (fmi2DoStep never returns fmi2Pending)", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s,
                             fmi2Real *value)
{
    Instance *c = (Instance *)comp;
    NEED_TYPE("fmi2GetRealStatus", fmi2CoSimulation);
    ENTER("fmi2GetRealStatus", MASK_STATUS);
    NEED_PTR("fmi2GetRealStatus", value, 1);
    if (s == fmi2LastSuccessfulTime) {
        *value = c->s.time;
        return fmi2OK;
    }
    logf_(c, fmi2Discard, CAT_WARNING, "fmi2GetRealStatus: status kind %d "
          "is not available", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s,
                                fmi2Integer *value)
{
    Instance *c = (Instance *)comp;
    (void)value;
    NEED_TYPE("fmi2GetIntegerStatus", fmi2CoSimulation);
    ENTER("fmi2GetIntegerStatus", MASK_STATUS);
    logf_(c, fmi2Discard, CAT_WARNING, "fmi2GetIntegerStatus: status kind "
          "%d is not available", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s,
                                fmi2Boolean *value)
{
    Instance *c = (Instance *)comp;
    NEED_TYPE("fmi2GetBooleanStatus", fmi2CoSimulation);
    ENTER("fmi2GetBooleanStatus", MASK_STATUS);
    NEED_PTR("fmi2GetBooleanStatus", value, 1);
    if (s == fmi2Terminated) {
        *value = fmi2False;
        return fmi2OK;
    }
    logf_(c, fmi2Discard, CAT_WARNING, "fmi2GetBooleanStatus: status kind "
          "%d is not available", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s,
                               fmi2String *value)
{
    Instance *c = (Instance *)comp;
    (void)value;
    NEED_TYPE("fmi2GetStringStatus", fmi2CoSimulation);
    ENTER("fmi2GetStringStatus", MASK_STATUS);
    logf_(c, fmi2Discard, CAT_WARNING, "fmi2GetStringStatus: status kind "
          "%d is not available", (int)s);
    return fmi2Discard;
}
