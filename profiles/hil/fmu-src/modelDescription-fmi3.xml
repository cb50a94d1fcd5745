<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="spring_damper" instantiationToken="{6c0b1f6e-6a4b-4d6e-9b43-loadsim-spring3}"
  description="Spring-damper virtual load: F_n = k_n_per_mm x_mm + c_n_s_per_mm v_mm_s (NaN after nan_after_s when that is >= 0)"
  generationTool="loadsim profiles/hil/fmu-src" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="spring_damper" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <Float64 name="time" valueReference="9" causality="independent" variability="continuous"/>
    <Float64 name="x_mm" valueReference="0" causality="input" variability="continuous" start="0"/>
    <Float64 name="v_mm_s" valueReference="1" causality="input" variability="continuous" start="0"/>
    <Float64 name="a_mm_s2" valueReference="2" causality="input" variability="continuous" start="0"/>
    <Float64 name="t_s" valueReference="3" causality="input" variability="continuous" start="0"/>
    <Float64 name="F_n" valueReference="4" causality="output" variability="continuous" initial="calculated"/>
    <Float64 name="k_n_per_mm" valueReference="5" causality="parameter" variability="fixed" start="300"/>
    <Float64 name="c_n_s_per_mm" valueReference="6" causality="parameter" variability="fixed" start="0"/>
    <Float64 name="nan_after_s" valueReference="7" causality="parameter" variability="fixed" start="-1"/>
    <Int32 name="steps" valueReference="8" causality="output" variability="discrete" initial="exact" start="0"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="4"/>
    <Output valueReference="8"/>
    <InitialUnknown valueReference="4"/>
  </ModelStructure>
</fmiModelDescription>
