"""The double-pendulum plant: a Python reference (:mod:`plant_model.reference`), the FMU's variable table
(:mod:`plant_model.variables`), its C sources (``plant_model/c``) and build (:mod:`plant_model.build`)."""
