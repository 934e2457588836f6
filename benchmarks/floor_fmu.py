"""A pythonfmu FMU that does nothing, or relays to a host object (benchmarks/bench_cosim.py).

Alone, every fmi2GetReal returns a constant list of the asked length and every fmi2SetReal
and fmi2DoStep does nothing: stepped with the master's own calls (as many, with as many
values), what is left is pythonfmu's C++/Python crossing and ctypes, the FMI cost no
adapter code can remove.

With ``relay`` set by the host process to an adapter object (fmus/), each call is passed
on to it unchanged, value references included (pythonfmu does not check them).  The same
adapter stepped through this FMU and straight from Python then differs by pythonfmu alone.
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Real

#: inputs and outputs each; above the widest get or set of the shipped scenarios (147)
N_VALUES = 200


class FloorFMU(Fmi2Slave):
    """pythonfmu FMU that does nothing, or passes every call on to ``self.relay``."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for i in range(N_VALUES):
            self.register_variable(Real(f"y{i}", causality=Fmi2Causality.output), nested=False)
        for i in range(N_VALUES):
            self.register_variable(Real(f"u{i}", causality=Fmi2Causality.input), nested=False)
        self._out = [0.0] * N_VALUES
        self.relay = None

    def get_real(self, vrs):
        if self.relay is not None:
            return self.relay.get_real(vrs)
        return self._out[:len(vrs)]

    def set_real(self, vrs, values):
        if self.relay is not None:
            self.relay.set_real(vrs, values)

    def do_step(self, current_time, step_size):
        if self.relay is not None:
            return self.relay.do_step(current_time, step_size)
        return True
