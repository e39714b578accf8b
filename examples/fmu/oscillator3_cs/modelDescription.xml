<?xml version="1.0" encoding="UTF-8"?>
<!-- The mass-spring-damper of ../oscillator as an FMI 3.0 Co-Simulation FMU (see oscillator3_cs.c). -->
<fmiModelDescription fmiVersion="3.0" modelName="Oscillator3CS" instantiationToken="{7b0c51e2-3f64-4d0a-b6c1-0c05130a0a08}"
                     description="m x'' = F - k x - c x'; outputs x, v, spring_force = k x + c v"
                     generationTool="cosim-bus examples/fmu" variableNamingConvention="structured">
  <CoSimulation modelIdentifier="oscillator3_cs" canHandleVariableCommunicationStepSize="true"
                maxOutputDerivativeOrder="0" hasEventMode="false"
                canGetAndSetFMUState="true" canSerializeFMUState="true"/>
  <LogCategories>
    <Category name="logStatusError" description="errors of the FMI calls"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.01"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="x" valueReference="1" causality="output" variability="continuous" initial="exact" start="1" description="position"/>
    <Float64 name="der(x)" valueReference="2" causality="local" variability="continuous" derivative="1"/>
    <Float64 name="v" valueReference="3" causality="output" variability="continuous" initial="exact" start="0" description="velocity"/>
    <Float64 name="der(v)" valueReference="4" causality="local" variability="continuous" derivative="3"/>
    <Float64 name="F" valueReference="5" causality="input" variability="continuous" start="0" description="force"/>
    <Float64 name="m" valueReference="6" causality="parameter" variability="fixed" initial="exact" start="1" description="mass"/>
    <Float64 name="k" valueReference="7" causality="parameter" variability="fixed" initial="exact" start="4" description="spring constant"/>
    <Float64 name="c" valueReference="8" causality="parameter" variability="fixed" initial="exact" start="0.4" description="damping"/>
    <Float64 name="spring_force" valueReference="9" causality="output" variability="continuous" initial="calculated" description="k x + c v"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="1" dependencies="1"/>
    <Output valueReference="3" dependencies="3"/>
    <Output valueReference="9" dependencies="1 3"/>
    <ContinuousStateDerivative valueReference="2" dependencies="3"/>
    <ContinuousStateDerivative valueReference="4" dependencies="1 3 5"/>
    <InitialUnknown valueReference="2" dependencies="3"/>
    <InitialUnknown valueReference="4" dependencies="1 3 5 6 7 8"/>
    <InitialUnknown valueReference="9" dependencies="1 3 7 8"/>
  </ModelStructure>
</fmiModelDescription>
