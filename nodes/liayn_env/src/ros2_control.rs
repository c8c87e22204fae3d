//! Which joints a robot drives, and through which interfaces: its ros2_control description
//! (`<ros2_control>` blocks, in the URDF or in a file of their own, as a ROS 2 user writes
//! them), or else its ROS 1 `<transmission>` elements.
//!
//! ```xml
//! <ros2_control name="Arm" type="system">
//!   <hardware><plugin>mock_components/GenericSystem</plugin></hardware>
//!   <joint name="shoulder">
//!     <command_interface name="effort"><param name="min">-30</param><param name="max">30</param></command_interface>
//!     <state_interface name="position"/>
//!     <state_interface name="velocity"/>
//!   </joint>
//! </ros2_control>
//! ```
//!
//! A `<command_interface>`'s `min` and `max` params, when given, bound the command (the
//! MuJoCo actuator's `ctrlrange`); otherwise the URDF's `<limit>` does. `<gpio>` and
//! `<sensor>` entries are not joints and are skipped.

use roxmltree::{Document, Node};

/// One command interface of a joint: `position`, `velocity`, `effort` or another name.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandSpec {
    pub name: String,
    pub min: Option<f64>,
    pub max: Option<f64>,
}

/// One joint of the hardware description.
#[derive(Debug, Clone, PartialEq)]
pub struct HardwareJoint {
    pub name: String,
    pub command_interfaces: Vec<CommandSpec>,
    pub state_interfaces: Vec<String>,
}

impl HardwareJoint {
    pub fn command(&self, interface: &str) -> Option<&CommandSpec> {
        self.command_interfaces.iter().find(|c| c.name == interface)
    }

    fn offered(&self) -> String {
        let names: Vec<&str> = self.command_interfaces.iter().map(|c| c.name.as_str()).collect();
        if names.is_empty() {
            "no command interface".into()
        } else {
            names.join(", ")
        }
    }
}

/// The driven joints, in the description's order, and where they were read.
#[derive(Debug, Clone, PartialEq)]
pub struct Hardware {
    pub joints: Vec<HardwareJoint>,
    /// `"ros2_control FILE"` or `"transmissions of FILE"`, for errors.
    pub source: String,
}

impl Hardware {
    /// Checks the description against the URDF's movable joints and the task's command
    /// interface: every joint exists and is movable, appears once, and offers `interface`.
    pub fn check(&self, movable: &[&str], all_joints: &[&str], interface: &str) -> Result<(), String> {
        let mut seen = std::collections::HashSet::new();
        for joint in &self.joints {
            let fail = |e: String| format!("{}: joint {:?}: {e}", self.source, joint.name);
            if !all_joints.contains(&joint.name.as_str()) {
                return Err(fail(format!("the URDF has no such joint; its movable joints: {}", movable.join(", "))));
            }
            if !movable.contains(&joint.name.as_str()) {
                return Err(fail("it is not a revolute, continuous or prismatic joint in the URDF".into()));
            }
            if !seen.insert(joint.name.as_str()) {
                return Err(fail("it is described twice".into()));
            }
            let supported = ["position", "velocity", "effort"];
            if !joint.command_interfaces.iter().any(|c| supported.contains(&c.name.as_str())) {
                return Err(fail(format!(
                    "it offers {}, none of which liayn drives (position, velocity, effort)",
                    joint.offered()
                )));
            }
            if joint.command(interface).is_none() {
                return Err(fail(format!(
                    "control.command_interface is {interface}, but it offers {}",
                    joint.offered()
                )));
            }
        }
        if self.joints.is_empty() {
            return Err(format!("{}: no joint is described", self.source));
        }
        Ok(())
    }
}

/// The `<ros2_control>` blocks of a document: a URDF (`<robot>` holding them), or a file
/// whose root is one `<ros2_control>`. `Ok(None)` when there is none.
pub fn from_text(text: &str, source: &str) -> Result<Option<Hardware>, String> {
    let doc = Document::parse(text).map_err(|e| format!("{source}: not XML: {e}"))?;
    let root = doc.root_element();
    let blocks: Vec<Node> = if root.has_tag_name("ros2_control") {
        vec![root]
    } else {
        root.children().filter(|n| n.has_tag_name("ros2_control")).collect()
    };
    check_no_xacro(&doc, source)?;
    if blocks.is_empty() {
        return Ok(None);
    }
    let source = format!("ros2_control {source}");
    let mut joints = Vec::new();
    for block in blocks {
        for joint in block.children().filter(|n| n.has_tag_name("joint")) {
            let line = doc.text_pos_at(joint.range().start).row;
            joints.push(parse_joint(joint).map_err(|e| format!("{source} line {line}: {e}"))?);
        }
    }
    Ok(Some(Hardware { joints, source }))
}

/// A xacro macro left unexpanded reads as nothing here; say so instead.
fn check_no_xacro(doc: &Document, source: &str) -> Result<(), String> {
    let xacro = doc.descendants().find(|n| {
        n.is_element() && n.tag_name().namespace().is_some_and(|ns| ns.contains("xacro"))
    });
    match xacro {
        Some(n) => Err(format!(
            "{source} line {}: <xacro:{}> is a xacro macro; expand the file first (`xacro FILE > FILE.urdf`)",
            doc.text_pos_at(n.range().start).row,
            n.tag_name().name()
        )),
        None => Ok(()),
    }
}

fn parse_joint(joint: Node) -> Result<HardwareJoint, String> {
    let name = joint.attribute("name").ok_or("a <joint> without a name")?.to_string();
    let mut command_interfaces = Vec::new();
    let mut state_interfaces = Vec::new();
    for element in joint.children().filter(Node::is_element) {
        let interface = element.attribute("name");
        match element.tag_name().name() {
            "command_interface" => {
                let interface =
                    interface.ok_or_else(|| format!("joint {name:?}: a <command_interface> without a name"))?;
                let param = |key: &str| -> Result<Option<f64>, String> {
                    let Some(p) = element.children().find(|p| p.has_tag_name("param") && p.attribute("name") == Some(key))
                    else {
                        return Ok(None);
                    };
                    let text = p.text().unwrap_or("").trim();
                    text.parse::<f64>().map(Some).map_err(|_| {
                        format!("joint {name:?}: command interface {interface:?}: param {key} = {text:?} is not a number")
                    })
                };
                command_interfaces.push(CommandSpec {
                    name: interface.to_string(),
                    min: param("min")?,
                    max: param("max")?,
                });
            }
            "state_interface" => state_interfaces
                .push(interface.ok_or_else(|| format!("joint {name:?}: a <state_interface> without a name"))?.to_string()),
            _ => {}
        }
    }
    Ok(HardwareJoint {
        name,
        command_interfaces,
        state_interfaces,
    })
}

/// The driven joints from ROS 1 `<transmission>` elements (`hardwareInterface` names such as
/// `hardware_interface/EffortJointInterface`). `Ok(None)` when there is none.
pub fn from_transmissions(text: &str, source: &str) -> Result<Option<Hardware>, String> {
    let doc = Document::parse(text).map_err(|e| format!("{source}: not XML: {e}"))?;
    let source = format!("transmissions of {source}");
    let mut joints = Vec::new();
    for transmission in doc.root_element().children().filter(|n| n.has_tag_name("transmission")) {
        for joint in transmission.children().filter(|n| n.has_tag_name("joint")) {
            let line = doc.text_pos_at(joint.range().start).row;
            let name = joint
                .attribute("name")
                .ok_or_else(|| format!("{source} line {line}: a <joint> without a name"))?;
            let interfaces = joint
                .children()
                .filter(|n| n.has_tag_name("hardwareInterface"))
                .filter_map(|n| n.text())
                .map(|t| ros1_interface(t.trim()).to_string())
                .map(|name| CommandSpec { name, min: None, max: None })
                .collect();
            joints.push(HardwareJoint {
                name: name.to_string(),
                command_interfaces: interfaces,
                state_interfaces: vec!["position".into(), "velocity".into()],
            });
        }
    }
    Ok((!joints.is_empty()).then_some(Hardware { joints, source }))
}

/// `hardware_interface/EffortJointInterface` (or `EffortJointInterface`) is `effort`, and so
/// on; other names are kept as written.
fn ros1_interface(text: &str) -> &str {
    match text.rsplit('/').next().unwrap_or(text) {
        "EffortJointInterface" => "effort",
        "PositionJointInterface" => "position",
        "VelocityJointInterface" => "velocity",
        _ => text,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BLOCK: &str = r#"<?xml version="1.0"?>
<robot name="arm">
  <ros2_control name="Arm" type="system">
    <hardware><plugin>mock_components/GenericSystem</plugin></hardware>
    <joint name="shoulder">
      <command_interface name="effort"><param name="min">-20</param><param name="max">20</param></command_interface>
      <command_interface name="position"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
    <joint name="elbow">
      <command_interface name="effort"/>
      <state_interface name="position"/>
    </joint>
    <sensor name="ft"><state_interface name="force.x"/></sensor>
  </ros2_control>
</robot>"#;

    #[test]
    fn a_ros2_control_block_gives_the_joints_their_interfaces_and_bounds() {
        let hardware = from_text(BLOCK, "arm.ros2_control.xml").unwrap().unwrap();
        let names: Vec<&str> = hardware.joints.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["shoulder", "elbow"], "in the description's order, sensors skipped");
        let effort = hardware.joints[0].command("effort").unwrap();
        assert_eq!((effort.min, effort.max), (Some(-20.0), Some(20.0)));
        assert_eq!(hardware.joints[0].state_interfaces, ["position", "velocity"]);
        hardware.check(&["shoulder", "elbow"], &["shoulder", "elbow", "tool"], "effort").unwrap();
    }

    #[test]
    fn a_description_that_does_not_fit_the_urdf_or_the_task_is_refused_by_name() {
        let hardware = from_text(BLOCK, "arm.ros2_control.xml").unwrap().unwrap();
        let e = hardware.check(&["shoulder"], &["shoulder", "tool"], "effort").unwrap_err();
        assert!(e.contains(r#"joint "elbow": the URDF has no such joint; its movable joints: shoulder"#), "{e}");
        let e = hardware.check(&["shoulder"], &["shoulder", "elbow"], "effort").unwrap_err();
        assert!(e.contains(r#"joint "elbow": it is not a revolute"#), "{e}");
        let e = hardware.check(&["shoulder", "elbow"], &["shoulder", "elbow"], "velocity").unwrap_err();
        assert!(e.contains("control.command_interface is velocity, but it offers effort, position"), "{e}");
        let odd = BLOCK.replace(r#"<command_interface name="effort"/>"#, r#"<command_interface name="acceleration"/>"#);
        let e = from_text(&odd, "arm.xml").unwrap().unwrap().check(&["shoulder", "elbow"], &["shoulder", "elbow"], "effort");
        let e = e.unwrap_err();
        assert!(e.contains(r#"joint "elbow": it offers acceleration, none of which liayn drives"#), "{e}");
        let bad = BLOCK.replace("<param name=\"max\">20</param>", "<param name=\"max\">lots</param>");
        let e = from_text(&bad, "arm.xml").unwrap_err();
        assert!(e.contains("line 5") && e.contains(r#"param max = "lots" is not a number"#), "{e}");
    }

    #[test]
    fn a_file_of_its_own_transmissions_and_xacro_are_read_or_named() {
        let own = r#"<ros2_control name="A" type="system"><joint name="j"><command_interface name="velocity"/></joint></ros2_control>"#;
        assert_eq!(from_text(own, "a.xml").unwrap().unwrap().joints[0].name, "j");
        assert_eq!(from_text("<robot name='r'/>", "r.urdf").unwrap(), None);
        let ros1 = r#"<robot name="r"><transmission name="t"><type>transmission_interface/SimpleTransmission</type>
            <joint name="hip"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
            <actuator name="m"><mechanicalReduction>1</mechanicalReduction></actuator></transmission></robot>"#;
        let hardware = from_transmissions(ros1, "r.urdf").unwrap().unwrap();
        assert_eq!(hardware.joints[0].command_interfaces[0].name, "effort");
        let xacro = r#"<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="r"><xacro:leg prefix="fl"/></robot>"#;
        let e = from_text(xacro, "r.urdf.xacro").unwrap_err();
        assert!(e.contains("<xacro:leg> is a xacro macro; expand the file first"), "{e}");
    }
}
