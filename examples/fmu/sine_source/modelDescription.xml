<?xml version="1.0" encoding="UTF-8"?>
<!-- A source without inputs: p' = w q, q' = -w p, y = A p (see sine_source.c). -->
<fmiModelDescription fmiVersion="2.0" modelName="SineSource" guid="{c2d8e0f5-9a1b-4e37-8f26-0c05130a0a04}"
                     description="p' = w q, q' = -w p, y = A p: y = A sin(w t) from p = 0, q = 1"
                     generationTool="cosim-bus examples/fmu" variableNamingConvention="structured"
                     numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="sine_source" providesDirectionalDerivative="true"/>
  <LogCategories>
    <Category name="logStatusError" description="errors of the FMI calls"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="10"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="p" valueReference="0" causality="local" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="der(p)" valueReference="1" causality="local" variability="continuous"><Real derivative="1"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="q" valueReference="2" causality="local" variability="continuous" initial="exact"><Real start="1"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="der(q)" valueReference="3" causality="local" variability="continuous"><Real derivative="3"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="w" valueReference="4" causality="parameter" variability="fixed" initial="exact" description="angular frequency"><Real start="2"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="A" valueReference="5" causality="parameter" variability="fixed" initial="exact" description="amplitude"><Real start="1.5"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="y" valueReference="6" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="7" dependencies="1"/>
    </Outputs>
    <Derivatives>
      <Unknown index="2" dependencies="3"/>
      <Unknown index="4" dependencies="1"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="2" dependencies="3 5"/>
      <Unknown index="4" dependencies="1 5"/>
      <Unknown index="7" dependencies="1 6"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
