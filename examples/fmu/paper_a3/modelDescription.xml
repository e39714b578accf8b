<?xml version="1.0" encoding="UTF-8"?>
<!-- Subsystem A of the paper's example as an FMI 3.0 Model Exchange FMU (see paper_a3.c). -->
<fmiModelDescription fmiVersion="3.0" modelName="PaperA3" instantiationToken="{4f1e3b1c-8d2a-4c59-9a57-0c05130a0a06}"
                     description="x1' = x2, x2' = -x1 - x2 - x3 + tan(u), x3' = x1 + x2, y = x1"
                     generationTool="cosim-bus examples/fmu" variableNamingConvention="structured">
  <ModelExchange modelIdentifier="paper_a3" providesDirectionalDerivatives="true"
                 canGetAndSetFMUState="true" canSerializeFMUState="true"/>
  <LogCategories>
    <Category name="logStatusError" description="errors of the FMI calls"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="10"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="x1" valueReference="1" causality="local" variability="continuous" initial="exact" start="1"/>
    <Float64 name="der(x1)" valueReference="2" causality="local" variability="continuous" derivative="1"/>
    <Float64 name="x2" valueReference="3" causality="local" variability="continuous" initial="exact" start="1"/>
    <Float64 name="der(x2)" valueReference="4" causality="local" variability="continuous" derivative="3"/>
    <Float64 name="x3" valueReference="5" causality="local" variability="continuous" initial="exact" start="1"/>
    <Float64 name="der(x3)" valueReference="6" causality="local" variability="continuous" derivative="5"/>
    <Float64 name="u" valueReference="7" causality="input" variability="continuous" start="0"/>
    <Float64 name="y" valueReference="8" causality="output" variability="continuous" initial="calculated"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="8" dependencies="1"/>
    <ContinuousStateDerivative valueReference="2" dependencies="3"/>
    <ContinuousStateDerivative valueReference="4" dependencies="1 3 5 7"/>
    <ContinuousStateDerivative valueReference="6" dependencies="1 3"/>
    <InitialUnknown valueReference="2" dependencies="3"/>
    <InitialUnknown valueReference="4" dependencies="1 3 5 7"/>
    <InitialUnknown valueReference="6" dependencies="1 3"/>
    <InitialUnknown valueReference="8" dependencies="1"/>
  </ModelStructure>
</fmiModelDescription>
