<?xml version="1.0" encoding="UTF-8"?>
<!-- Subsystem A of the paper's example as an FMI 2.0 Model Exchange FMU (see paper_a.c). -->
<fmiModelDescription fmiVersion="2.0" modelName="PaperA" guid="{4f1e3b1c-8d2a-4c59-9a57-0c05130a0a01}"
                     description="x1' = x2, x2' = -x1 - x2 - x3 + tan(u), x3' = x1 + x2, y = x1"
                     generationTool="cosim-bus examples/fmu" numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="paper_a" providesDirectionalDerivative="true"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="x1" valueReference="0" causality="local" variability="continuous" initial="exact"><Real start="1"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="x2" valueReference="1" causality="local" variability="continuous" initial="exact"><Real start="1"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="der(x1)" valueReference="1" causality="local" variability="continuous"><Real derivative="1"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="der(x2)" valueReference="2" causality="local" variability="continuous"><Real derivative="2"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="x3" valueReference="3" causality="local" variability="continuous" initial="exact"><Real start="1"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="der(x3)" valueReference="4" causality="local" variability="continuous"><Real derivative="5"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="u" valueReference="5" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="y" valueReference="0" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="8" dependencies="1"/>
    </Outputs>
    <Derivatives>
      <Unknown index="3" dependencies="2"/>
      <Unknown index="4" dependencies="1 2 5 7"/>
      <Unknown index="6" dependencies="1 2"/>
    </Derivatives>
  </ModelStructure>
</fmiModelDescription>
