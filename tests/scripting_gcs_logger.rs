//! `gcs:send_named_float` and `logger:write` in the scripting stand-in, with the checks of
//! ArduPilot's bindings: bindings.desc (`send_named_float void string float'skip_check`, three
//! arguments with the singleton) and AP_Logger_Write in lua_bindings.cpp (name under 5
//! characters, labels under 58, format under 15, one label and one value per format
//! character, optional units and multipliers of the format's length, each value of its type).

use nfft::scripting::{LogValue, ScriptHost};

fn run(host: &ScriptHost, code: &str) -> Result<(), String> {
    host.lua().load(code).exec().map_err(|e| e.to_string())
}

fn err(code: &str) -> String {
    let host = ScriptHost::new().unwrap();
    run(&host, code).expect_err(code)
}

#[test]
fn send_named_float_records_the_name_as_mavlink_carries_it() {
    let host = ScriptHost::new().unwrap();
    host.state_mut().now_ms = 1234;
    run(&host, "gcs:send_named_float('NFE3', 0.25)").unwrap();
    run(&host, "gcs:send_named_float('ABCDEFGHIJKLMN', 7)").unwrap();
    run(&host, "gcs:send_named_float('S', '2.5')").unwrap();
    let st = host.state();
    let got: Vec<(u64, &str, f32)> = st
        .named_floats
        .iter()
        .map(|n| (n.time_ms, n.name.as_str(), n.value))
        .collect();
    assert_eq!(
        got,
        vec![
            (1234, "NFE3", 0.25),
            (1234, "ABCDEFGHIJ", 7.0),
            (1234, "S", 2.5)
        ]
    );
}

#[test]
fn send_named_float_refuses_what_the_binding_refuses() {
    assert!(err("gcs:send_named_float('A')").contains("expected 3 arguments got 2"));
    assert!(err("gcs:send_named_float('A', 1, 2)").contains("expected 3 arguments got 4"));
    assert!(err("gcs:send_named_float('A', {})").contains("number expected"));
    assert!(err("gcs:send_named_float({}, 1)").contains("string expected"));
    assert!(err("gcs:send_named_float('A', 'x')").contains("number expected"));
}

#[test]
fn logger_write_records_values_by_format_with_or_without_units() {
    let host = ScriptHost::new().unwrap();
    host.state_mut().now_ms = 77;
    run(
        &host,
        "logger:write('NFFT', 'St,Seq,E1', 'BBf', 1, 200, 0.5)
         logger:write('AB_1', 'A,B,C', 'hIN', 'm-n', '-0-', -3, 70000, 'sixteen chars ok')
         logger:write('Q', 'On', 'B', true)",
    )
    .unwrap();
    let st = host.state();
    assert_eq!(st.log.len(), 3);
    let r = &st.log[0];
    assert_eq!(
        (r.time_ms, r.name.as_str(), r.format.as_str()),
        (77, "NFFT", "BBf")
    );
    assert_eq!(
        r.values,
        vec![LogValue::Int(1), LogValue::Int(200), LogValue::Float(0.5)]
    );
    assert_eq!(r.float("E1"), Some(0.5));
    assert_eq!(
        st.log[1].values,
        vec![
            LogValue::Int(-3),
            LogValue::Int(70000),
            LogValue::Text("sixteen chars ok".into())
        ]
    );
    assert_eq!(st.log[2].values, vec![LogValue::Int(1)]);
}

#[test]
fn logger_write_refuses_what_ap_logger_write_refuses() {
    for (code, why) in [
        ("logger:write('NFFT', 'A')", "too few arguments"),
        ("logger:write('NFFTX', 'A', 'f', 1)", "Name must be 4 or less chars long"),
        (
            "logger:write('N', string.rep('a', 58), 'f', 1)",
            "labels must be less than 58 chars long",
        ),
        (
            "logger:write('N', 'a,b,c,d,e,f,g,h,i,j,k,l,m,n,o,p', string.rep('f', 16), 1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16)",
            "format must be less than 15 chars long",
        ),
        ("logger:write('N', 'A,B', 'f', 1)", "label does not match format"),
        ("logger:write('N', 'A,B', 'ff', 1)", "format does not match No. of arguments"),
        ("logger:write('N', 'A,B', 'ff', 'm', '--', 1, 2)", "units must be same length as format"),
        ("logger:write('N', 'A', 'B', 256)", "out of range"),
        ("logger:write('N', 'A', 'B', 1.5)", "no integer representation"),
        ("logger:write('N', 'A', 'H', -1)", "out of range"),
        ("logger:write('N', 'A', 'f', {})", "number expected"),
        ("logger:write('N', 'A', 'n', 'five!')", "too long for n format"),
        ("logger:write('N', 'A', 'x', 1)", "x unsupported format"),
    ] {
        let e = err(code);
        assert!(e.contains(why), "{code}: {e}");
    }
    // 57 characters of labels and 15 of format are the most it takes.
    let host = ScriptHost::new().unwrap();
    run(
        &host,
        "logger:write('N', string.rep('a', 54) .. ',bc', 'ff', 1, 2)
         logger:write('N2', 'a,b,c,d,e,f,g,h,i,j,k,l,m,n,o', string.rep('B', 15), 1,2,3,4,5,6,7,8,9,10,11,12,13,14,15)",
    )
    .unwrap();
    assert_eq!(host.state().log.len(), 2);
}
