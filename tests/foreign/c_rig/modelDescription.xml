<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="c_rig" guid="{6d1c7c2e-3f8a-4b8e-9a57-0c11f0a1e2b3}"
  description="single-link flexible-joint rig written in C (arm angle from upright, counted the other way)"
  generationTool="hand-written C" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="c_rig" canHandleVariableCommunicationStepSize="true" canGetAndSetFMUstate="true"
    canSerializeFMUstate="true" canNotUseMemoryManagementFunctions="true"/>
  <UnitDefinitions>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="rad/s"><BaseUnit s="-1" rad="1"/></Unit>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="A"><BaseUnit A="1"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="kg.m2"><BaseUnit kg="1" m="2"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="N.m/rad"><BaseUnit kg="1" m="2" s="-2" rad="-1"/></Unit>
    <Unit name="N.m.s/rad"><BaseUnit kg="1" m="2" s="-1" rad="-1"/></Unit>
    <Unit name="N.m/A"><BaseUnit kg="1" m="2" s="-2" A="-1"/></Unit>
    <Unit name="V.s/rad"><BaseUnit kg="1" m="2" s="-2" A="-1" rad="-1"/></Unit>
    <Unit name="H"><BaseUnit kg="1" m="2" s="-2" A="-2"/></Unit>
    <Unit name="Ohm"><BaseUnit kg="1" m="2" s="-3" A="-2"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="20" stepSize="0.01"/>
  <ModelVariables>
    <ScalarVariable name="arm_mass" valueReference="0" causality="parameter" variability="fixed" initial="exact" description="arm mass"><Real unit="kg" min="0" start="0.353"/></ScalarVariable>
    <ScalarVariable name="arm_com" valueReference="1" causality="parameter" variability="fixed" initial="exact" description="pivot to centre of mass"><Real unit="m" min="0" start="0.15"/></ScalarVariable>
    <ScalarVariable name="arm_inertia" valueReference="2" causality="parameter" variability="fixed" initial="exact" description="arm inertia about its centre of mass"><Real unit="kg.m2" min="0" start="0.00265"/></ScalarVariable>
    <ScalarVariable name="gravity" valueReference="3" causality="parameter" variability="fixed" initial="exact" description="gravity"><Real unit="m/s2" start="9.81"/></ScalarVariable>
    <ScalarVariable name="spring_k" valueReference="4" causality="parameter" variability="fixed" initial="exact" description="joint stiffness"><Real unit="N.m/rad" min="0" start="2.0"/></ScalarVariable>
    <ScalarVariable name="rotor_J" valueReference="5" causality="parameter" variability="fixed" initial="exact" description="rotor inertia"><Real unit="kg.m2" min="0" start="0.002"/></ScalarVariable>
    <ScalarVariable name="rotor_B" valueReference="6" causality="parameter" variability="fixed" initial="exact" description="rotor viscous friction"><Real unit="N.m.s/rad" min="0" start="0.005"/></ScalarVariable>
    <ScalarVariable name="gear_r" valueReference="7" causality="parameter" variability="fixed" initial="exact" description="transmission ratio"><Real min="0" start="1.0"/></ScalarVariable>
    <ScalarVariable name="k_torque" valueReference="8" causality="parameter" variability="fixed" initial="exact" description="torque constant"><Real unit="N.m/A" min="0" start="0.234"/></ScalarVariable>
    <ScalarVariable name="k_emf" valueReference="9" causality="parameter" variability="fixed" initial="exact" description="back-emf constant"><Real unit="V.s/rad" min="0" start="0.26"/></ScalarVariable>
    <ScalarVariable name="L_arm" valueReference="10" causality="parameter" variability="fixed" initial="exact" description="armature inductance"><Real unit="H" min="0" start="0.0025"/></ScalarVariable>
    <ScalarVariable name="R_arm" valueReference="11" causality="parameter" variability="fixed" initial="exact" description="armature resistance"><Real unit="Ohm" min="0" start="2.5"/></ScalarVariable>
    <ScalarVariable name="substeps" valueReference="0" causality="parameter" variability="fixed" initial="exact" description="RK4 substeps per communication step"><Integer min="1" start="200"/></ScalarVariable>
    <ScalarVariable name="drive_voltage" valueReference="12" causality="input" variability="continuous" description="motor terminal voltage"><Real unit="V" start="0"/></ScalarVariable>
    <ScalarVariable name="arm_angle" valueReference="13" causality="output" variability="continuous" initial="exact" description="arm angle from upright, counted against fjedr's theta"><Real unit="rad" start="3.141592653589793"/></ScalarVariable>
    <ScalarVariable name="arm_rate" valueReference="14" causality="output" variability="continuous" initial="exact" description="arm angular rate, same sense as arm_angle"><Real unit="rad/s" start="0"/></ScalarVariable>
    <ScalarVariable name="rotor_angle_out" valueReference="15" causality="output" variability="continuous" initial="exact" description="rotor angle referred to the gear output (gear_r * rotor angle)"><Real unit="rad" start="0"/></ScalarVariable>
    <ScalarVariable name="current" valueReference="16" causality="output" variability="continuous" initial="exact" description="armature current"><Real unit="A" start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="15" dependencies=""/>
      <Unknown index="16" dependencies=""/>
      <Unknown index="17" dependencies=""/>
      <Unknown index="18" dependencies=""/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
