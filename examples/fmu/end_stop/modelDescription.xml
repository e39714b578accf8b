<?xml version="1.0" encoding="UTF-8"?>
<!-- A position against an end stop, with one event indicator (see end_stop.c). -->
<fmiModelDescription fmiVersion="2.0" modelName="EndStop" guid="{a3c9d2e4-51f7-4b1e-8e0d-0c05130a0a02}"
                     description="x' = u - contact k (x - 1), contact switched at x = 1; y = x"
                     generationTool="cosim-bus examples/fmu" numberOfEventIndicators="1">
  <ModelExchange modelIdentifier="end_stop" providesDirectionalDerivative="true"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="x" valueReference="0" causality="local" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="der(x)" valueReference="1" causality="local" variability="continuous"><Real derivative="1"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="u" valueReference="2" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="k" valueReference="3" causality="parameter" variability="fixed" initial="exact"><Real start="10"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="y" valueReference="0" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="enabled" valueReference="0" causality="parameter" variability="fixed" initial="exact"><Boolean start="true"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="5" dependencies="1"/>
    </Outputs>
    <Derivatives>
      <Unknown index="2" dependencies="1 3"/>
    </Derivatives>
  </ModelStructure>
</fmiModelDescription>
