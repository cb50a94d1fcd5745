<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="spring_damper" guid="{6c0b1f6e-6a4b-4d6e-9b43-loadsim-spring}"
  description="Spring-damper virtual load: F_n = k_n_per_mm x_mm + c_n_s_per_mm v_mm_s (NaN after nan_after_s when that is >= 0)"
  generationTool="loadsim profiles/hil/fmu-src" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="spring_damper" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="x_mm" valueReference="0" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="v_mm_s" valueReference="1" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="a_mm_s2" valueReference="2" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="t_s" valueReference="3" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="F_n" valueReference="4" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="k_n_per_mm" valueReference="5" causality="parameter" variability="fixed" initial="exact"><Real start="300"/></ScalarVariable>
    <ScalarVariable name="c_n_s_per_mm" valueReference="6" causality="parameter" variability="fixed" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="nan_after_s" valueReference="7" causality="parameter" variability="fixed" initial="exact"><Real start="-1"/></ScalarVariable>
    <ScalarVariable name="steps" valueReference="0" causality="output" variability="discrete" initial="exact"><Integer start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="5"/>
      <Unknown index="9"/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
