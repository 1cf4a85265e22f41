//! `modelDescription.xml`, generated from the variable table.

use crate::config::FmuConfig;
use crate::instance::MAX_STEP_S;
use crate::variables::{variables, Causality};

/// The FMU's model identifier: the shared library is `binaries/<platform>/moldosc_plant.so`.
pub const MODEL_IDENTIFIER: &str = "moldosc_plant";

/// SI base-unit exponents `(kg, m, s, rad)` of the units the table uses;
/// `None` for a unit with a fractional exponent (FMI 2.0 allows integers only).
fn base_units(unit: &str) -> Option<[i32; 4]> {
    Some(match unit {
        "s" => [0, 0, 1, 0],
        "m" => [0, 1, 0, 0],
        "m/s" => [0, 1, -1, 0],
        "m/s2" => [0, 1, -2, 0],
        "m2" => [0, 2, 0, 0],
        "m3" => [0, 3, 0, 0],
        "m4" => [0, 4, 0, 0],
        "kg" => [1, 0, 0, 0],
        "kg/m3" => [1, -3, 0, 0],
        "kg/(m.s)" => [1, -1, -1, 0],
        "kg.m/s" => [1, 1, -1, 0],
        "N" => [1, 1, -2, 0],
        "N.s/m" => [1, 0, -1, 0],
        "Pa" => [1, -1, -2, 0],
        "rad/s" => [0, 0, -1, 1],
        "1" => [0, 0, 0, 0],
        _ => return None,
    })
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// The complete `modelDescription.xml` of an FMU of `config`.
pub fn model_description(config: &FmuConfig) -> String {
    let vars = variables(config);
    let mut units: Vec<&str> = vars.iter().map(|v| v.unit).collect();
    units.sort_unstable();
    units.dedup();
    let controller = match config.controller {
        crate::config::ControllerKind::None => "no controller: the input u is the spool command".to_string(),
        crate::config::ControllerKind::P => format!("internal P controller at {} Hz, input r", config.rate_hz()),
        crate::config::ControllerKind::Imc => {
            let filters = &config.spec.controller.filters;
            format!(
                "internal P + internal-model filters at {:?} Hz (phases {:?} deg) at {} Hz, input r",
                filters.iter().map(|f| f.frequency_hz).collect::<Vec<_>>(),
                filters.iter().map(|f| f.phase_deg).collect::<Vec<_>>(),
                config.rate_hz()
            )
        }
    };
    let mut x = String::new();
    x += "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n";
    x += &format!(
        "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"moldosc {}\" guid=\"{}\" description=\"{}\" \
         generationTool=\"moldosc {}\" variableNamingConvention=\"flat\" numberOfEventIndicators=\"0\">\n",
        escape(&config.spec.name),
        config.guid(),
        escape(&format!(
            "Mold oscillator: nonlinear hydraulic servo, pivoted Timoshenko beam ({} n = {}), mold; {}; {} integrator; \
             one fmi2DoStep spans at most {MAX_STEP_S} s (fmi2Error beyond: split the step)",
            config.spec.plant.scheme, config.spec.plant.n, controller, config.spec.solver.integrator
        )),
        env!("CARGO_PKG_VERSION"),
    );
    x += &format!(
        "  <CoSimulation modelIdentifier=\"{MODEL_IDENTIFIER}\" canHandleVariableCommunicationStepSize=\"true\" \
         canInterpolateInputs=\"false\" maxOutputDerivativeOrder=\"0\" canRunAsynchronuously=\"false\" \
         canBeInstantiatedOnlyOncePerProcess=\"false\" canNotUseMemoryManagementFunctions=\"true\" \
         canGetAndSetFMUstate=\"true\" canSerializeFMUstate=\"true\" providesDirectionalDerivative=\"false\"/>\n"
    );
    x += "  <UnitDefinitions>\n";
    for unit in &units {
        match base_units(unit) {
            Some([kg, m, s, rad]) => {
                let mut attrs = String::new();
                for (name, e) in [("kg", kg), ("m", m), ("s", s), ("rad", rad)] {
                    if e != 0 {
                        attrs += &format!(" {name}=\"{e}\"");
                    }
                }
                x += &format!("    <Unit name=\"{}\"><BaseUnit{attrs}/></Unit>\n", escape(unit));
            }
            None => x += &format!("    <Unit name=\"{}\"/>\n", escape(unit)),
        }
    }
    x += "  </UnitDefinitions>\n";
    x += "  <LogCategories>\n    <Category name=\"logStatusError\" description=\"errors\"/>\n    \
          <Category name=\"logAll\" description=\"everything\"/>\n  </LogCategories>\n";
    x += &format!(
        "  <DefaultExperiment startTime=\"0\" stopTime=\"10\" stepSize=\"{:?}\"/>\n",
        1.0 / config.rate_hz()
    );
    // The bound on one step, for a tool that reads it (FMI 2.0 has no attribute for it).
    x += &format!(
        "  <VendorAnnotations>\n    <Tool name=\"moldosc\">\n      <Limits maxCommunicationStepSize=\"{MAX_STEP_S:?}\" \
         unit=\"s\"/>\n    </Tool>\n  </VendorAnnotations>\n"
    );
    x += "  <ModelVariables>\n";
    for v in &vars {
        let (causality, variability, initial) = match v.causality {
            Causality::Independent => ("independent", "continuous", None),
            Causality::Input => ("input", "continuous", None),
            Causality::Output => ("output", "continuous", None),
            Causality::Parameter => ("parameter", "fixed", Some("exact")),
        };
        x += &format!(
            "    <ScalarVariable name=\"{}\" valueReference=\"{}\" description=\"{}\" causality=\"{causality}\" \
             variability=\"{variability}\"{}>\n",
            escape(&v.name),
            v.value_reference,
            escape(&v.description),
            initial.map(|i| format!(" initial=\"{i}\"")).unwrap_or_default(),
        );
        let start = v.start.map(|s| format!(" start=\"{s:?}\"")).unwrap_or_default();
        let range = v.range.map(|r| format!(" min=\"{:?}\" max=\"{:?}\"", r.min, r.max)).unwrap_or_default();
        x += &format!("      <Real unit=\"{}\"{range}{start}/>\n    </ScalarVariable>\n", escape(v.unit));
    }
    x += "  </ModelVariables>\n  <ModelStructure>\n    <Outputs>\n";
    let outputs: Vec<usize> =
        vars.iter().enumerate().filter(|(_, v)| v.causality == Causality::Output).map(|(i, _)| i + 1).collect();
    for i in &outputs {
        x += &format!("      <Unknown index=\"{i}\"/>\n");
    }
    x += "    </Outputs>\n    <InitialUnknowns>\n";
    for i in &outputs {
        x += &format!("      <Unknown index=\"{i}\"/>\n");
    }
    x += "    </InitialUnknowns>\n  </ModelStructure>\n</fmiModelDescription>\n";
    x
}
