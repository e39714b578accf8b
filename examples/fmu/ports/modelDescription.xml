<?xml version="1.0" encoding="UTF-8"?>
<!-- Inputs and outputs of every kind: continuous and discrete Real, Integer, Boolean (see ports.c). -->
<fmiModelDescription fmiVersion="2.0" modelName="Ports" guid="{e5f1a7b3-2c48-4d9e-a0b5-0c05130a0a05}"
                     description="x' = enable ? gain gear u - x : -x; y = x, count = event iterations, positive = x > 0"
                     generationTool="cosim-bus examples/fmu" variableNamingConvention="structured"
                     numberOfEventIndicators="1">
  <ModelExchange modelIdentifier="ports" providesDirectionalDerivative="true"/>
  <LogCategories>
    <Category name="logStatusError" description="errors of the FMI calls"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="4"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="x" valueReference="0" causality="local" variability="continuous" initial="exact"><Real start="-1"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="der(x)" valueReference="1" causality="local" variability="continuous"><Real derivative="1"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="u" valueReference="2" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="gain" valueReference="3" causality="input" variability="discrete"><Real start="1"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="gear" valueReference="0" causality="input" variability="discrete"><Integer start="1"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="enable" valueReference="0" causality="input" variability="discrete"><Boolean start="true"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="y" valueReference="0" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="count" valueReference="1" causality="output" variability="discrete" initial="calculated" description="event iterations so far"><Integer/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="positive" valueReference="1" causality="output" variability="discrete" initial="calculated" description="x > 0, switched at events"><Boolean/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="7" dependencies="1"/>
      <Unknown index="8" dependencies=""/>
      <Unknown index="9" dependencies="1"/>
    </Outputs>
    <Derivatives>
      <Unknown index="2" dependencies="1 3 4 5 6"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="2" dependencies="1 3 4 5 6"/>
      <Unknown index="7" dependencies="1"/>
      <Unknown index="8" dependencies=""/>
      <Unknown index="9" dependencies="1"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
