"""The simulated cell in SimPy: processes that schedule the plant (:mod:`latsim.plant`) and
the run loop (:mod:`latsim.runtime`), the simulated operator, inference delay and latency
models, on 3 kHz ticks; in virtual time or, with ``simpy.rt``, in wall time."""
