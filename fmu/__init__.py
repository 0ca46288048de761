"""FMUs: export masndo's models (FMI 2.0), import FMI 2.0 and 3.0 plants.

Layering, as in FMPy: fmpy's wrappers (`fmpy.fmi2.FMU2Model`,
`fmpy.fmi3.FMU3Model` ...) talk to the FMU's C API; `archive` checks and
unzips an FMU (FMI 2.0 or 3.0; FMI 1.0 is refused); `block.FMUPlant` wraps
a Model Exchange FMU as a `control.NonlinearIOSystem` that speaks the
event protocol of `masndo.events` (state, time and step events, discrete
inputs set at events, Integer and Boolean outputs as float signals,
stateless FMUs) and `cosim_block.FMUSlave` a Co-Simulation FMU as a
discrete-time one (one ``fmi2DoStep`` per sample); `_fmi3` holds the FMI
3.0 log callback and type tables both blocks use; `codegen` and `export`
generate C99 from a model's single SymPy definition and build an FMU with
both Model Exchange and Co-Simulation (`export_fmu`);
`protocol_codegen` prints an agent's controller from its protocol
definition and `network_export` builds from it, on the generic ODE runtime
``c/masndo_ode_fmu.c``, one agent's controller (`export_controller_fmu`)
or a whole closed loop (`export_network_fmu`) as FMI 2.0 ME + CS FMUs.

Naming convention (shared by the exporter, the import block and the swap):
inputs ``u[k]`` and ``d1[l] .. dn[l]``, outputs ``x1[l] .. xn[l]`` (every
state) and ``D1[l] .. Dn[l]`` (compound disturbance), the model's constants
as parameters.
"""

from masndo.fmu.archive import SUPPORTED_FMI_VERSIONS, check_fmu
from masndo.fmu.block import FMUPlant
from masndo.fmu.cosim_block import FMUSlave
from masndo.fmu.export import export_fmu
from masndo.fmu.network_export import (export_controller_fmu,
                                       export_network_fmu)

__all__ = ["export_fmu", "export_network_fmu", "export_controller_fmu",
           "FMUPlant", "FMUSlave", "check_fmu",
           "SUPPORTED_FMI_VERSIONS"]
