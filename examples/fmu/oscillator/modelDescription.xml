<?xml version="1.0" encoding="UTF-8"?>
<!-- A mass-spring-damper, m x'' = F - k x - c x', declared as Modelica tools export it (see oscillator.c):
     the output x is the state, the derivatives are variables of their own. -->
<fmiModelDescription fmiVersion="2.0" modelName="Oscillator" guid="{7b0c51e2-3f64-4d0a-b6c1-0c05130a0a03}"
                     description="m x'' = F - k x - c x'; output x"
                     generationTool="cosim-bus examples/fmu" variableNamingConvention="structured"
                     numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="oscillator" providesDirectionalDerivative="true"/>
  <LogCategories>
    <Category name="logStatusError" description="errors of the FMI calls"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="10"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="x" valueReference="0" causality="output" variability="continuous" initial="exact" description="position"><Real start="1"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="der(x)" valueReference="1" causality="local" variability="continuous"><Real derivative="1"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="v" valueReference="2" causality="local" variability="continuous" initial="exact" description="velocity"><Real start="0"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="der(v)" valueReference="3" causality="local" variability="continuous"><Real derivative="3"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="F" valueReference="4" causality="input" variability="continuous" description="force"><Real start="0"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="m" valueReference="5" causality="parameter" variability="fixed" initial="exact" description="mass"><Real start="1"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="k" valueReference="6" causality="parameter" variability="fixed" initial="exact" description="spring constant"><Real start="4"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="c" valueReference="7" causality="parameter" variability="fixed" initial="exact" description="damping"><Real start="0.4"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies="1"/>
    </Outputs>
    <Derivatives>
      <Unknown index="2" dependencies="3"/>
      <Unknown index="4" dependencies="1 3 5"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="2" dependencies="3"/>
      <Unknown index="4" dependencies="1 3 5 6 7 8"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
