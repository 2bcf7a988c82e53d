"""What an FMU adapter of the controller needs, standard library only: the variable table
(:mod:`dobcore.fmu.variables`), the exchange block's hand-over to the native loader
(:mod:`dobcore.fmu.exchange`), the sampling clock (:mod:`dobcore.fmu.clock`), the state blob
(:mod:`dobcore.fmu.state_format`) and the backend choice (:mod:`dobcore.fmu.runtime`).
``fmu_src/native/`` holds their C twins for the Python-free FMU."""
