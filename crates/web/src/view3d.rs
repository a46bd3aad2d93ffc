//! WebGL2 renderer of the preview [`Scene`], with an orbit camera.

use nalgebra::{Matrix4, Perspective3, Point3, Vector3};
use wasm_bindgen::JsCast;
use web_sys::{
    HtmlCanvasElement, WebGl2RenderingContext as Gl, WebGlBuffer, WebGlProgram, WebGlShader,
    WebGlUniformLocation, WebGlVertexArrayObject,
};

use crate::scene::{Scene, Vertex};

const VERTEX_SHADER: &str = r#"#version 300 es
layout(location = 0) in vec3 a_pos;
layout(location = 1) in vec3 a_normal;
layout(location = 2) in vec3 a_color;
uniform mat4 u_mvp;
out vec3 v_normal;
out vec3 v_color;
void main() {
  gl_Position = u_mvp * vec4(a_pos, 1.0);
  v_normal = a_normal;
  v_color = a_color;
}"#;

const FRAGMENT_SHADER: &str = r#"#version 300 es
precision mediump float;
in vec3 v_normal;
in vec3 v_color;
uniform float u_lit;
out vec4 out_color;
void main() {
  vec3 light = normalize(vec3(0.4, -0.6, 0.8));
  float diffuse = abs(dot(normalize(v_normal + vec3(1e-6)), light));
  float shade = mix(1.0, 0.35 + 0.65 * diffuse, u_lit);
  out_color = vec4(v_color * shade, 1.0);
}"#;

/// Where the viewer looks from: spherical coordinates around a target point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Orbit {
    /// Rotation about the base Z axis, radians.
    pub yaw: f64,
    /// Elevation above the XY plane, radians.
    pub pitch: f64,
    /// Distance to the target, mm.
    pub distance_mm: f64,
    /// Point looked at, base frame, mm.
    pub target: Vector3<f64>,
}

impl Default for Orbit {
    fn default() -> Self {
        Self {
            yaw: -0.9,
            pitch: 0.45,
            distance_mm: 2600.0,
            target: Vector3::new(400.0, 0.0, 500.0),
        }
    }
}

impl Orbit {
    /// Drags the view by a mouse movement in pixels.
    pub fn drag(&mut self, dx: f64, dy: f64) {
        self.yaw -= dx * 0.008;
        self.pitch = (self.pitch + dy * 0.008).clamp(-1.45, 1.45);
    }

    /// Zooms in (negative) or out (positive) by a wheel delta.
    pub fn zoom(&mut self, delta: f64) {
        self.distance_mm = (self.distance_mm * (1.0 + delta * 0.001)).clamp(200.0, 10_000.0);
    }

    /// The eye position in the base frame.
    pub fn eye(&self) -> Vector3<f64> {
        self.target
            + Vector3::new(
                libm::cos(self.pitch) * libm::cos(self.yaw),
                libm::cos(self.pitch) * libm::sin(self.yaw),
                libm::sin(self.pitch),
            ) * self.distance_mm
    }

    /// Projection times view for a viewport aspect ratio.
    pub fn view_projection(&self, aspect: f64) -> Matrix4<f32> {
        let eye = self.eye();
        let view = Matrix4::look_at_rh(
            &Point3::from(eye),
            &Point3::from(self.target),
            &Vector3::z(),
        );
        let proj = Perspective3::new(aspect.max(0.1), 0.7, 10.0, 20_000.0);
        (proj.as_matrix() * view).cast::<f32>()
    }
}

/// The WebGL2 state of one preview canvas.
pub struct Renderer {
    gl: Gl,
    canvas: HtmlCanvasElement,
    program: WebGlProgram,
    vao: WebGlVertexArrayObject,
    buffer: WebGlBuffer,
    u_mvp: Option<WebGlUniformLocation>,
    u_lit: Option<WebGlUniformLocation>,
}

fn compile(gl: &Gl, kind: u32, src: &str) -> Result<WebGlShader, String> {
    let shader = gl.create_shader(kind).ok_or("cannot create shader")?;
    gl.shader_source(&shader, src);
    gl.compile_shader(&shader);
    if gl
        .get_shader_parameter(&shader, Gl::COMPILE_STATUS)
        .as_bool()
        .unwrap_or(false)
    {
        Ok(shader)
    } else {
        Err(gl.get_shader_info_log(&shader).unwrap_or_default())
    }
}

fn as_bytes(v: &[Vertex]) -> Vec<f32> {
    v.iter()
        .flat_map(|v| v.pos.into_iter().chain(v.normal).chain(v.color))
        .collect()
}

impl Renderer {
    /// Sets up WebGL2 on the canvas; an error names what the browser lacks.
    pub fn new(canvas: HtmlCanvasElement) -> Result<Self, String> {
        // preserveDrawingBuffer: screenshots and pixel reads see the last frame.
        let options = js_sys::Object::new();
        let _ = js_sys::Reflect::set(&options, &"preserveDrawingBuffer".into(), &true.into());
        let gl: Gl = canvas
            .get_context_with_context_options("webgl2", &options)
            .map_err(|_| "WebGL2 is not available in this browser".to_string())?
            .ok_or("WebGL2 is not available in this browser")?
            .dyn_into()
            .map_err(|_| "WebGL2 context has an unexpected type".to_string())?;
        let vs = compile(&gl, Gl::VERTEX_SHADER, VERTEX_SHADER)?;
        let fs = compile(&gl, Gl::FRAGMENT_SHADER, FRAGMENT_SHADER)?;
        let program = gl.create_program().ok_or("cannot create program")?;
        gl.attach_shader(&program, &vs);
        gl.attach_shader(&program, &fs);
        gl.link_program(&program);
        if !gl
            .get_program_parameter(&program, Gl::LINK_STATUS)
            .as_bool()
            .unwrap_or(false)
        {
            return Err(gl.get_program_info_log(&program).unwrap_or_default());
        }
        let vao = gl
            .create_vertex_array()
            .ok_or("cannot create vertex array")?;
        let buffer = gl.create_buffer().ok_or("cannot create buffer")?;
        gl.bind_vertex_array(Some(&vao));
        gl.bind_buffer(Gl::ARRAY_BUFFER, Some(&buffer));
        let stride: i32 = 9 * 4;
        for (loc, offset) in [(0u32, 0i32), (1, 12), (2, 24)] {
            gl.enable_vertex_attrib_array(loc);
            gl.vertex_attrib_pointer_with_i32(loc, 3, Gl::FLOAT, false, stride, offset);
        }
        let u_mvp = gl.get_uniform_location(&program, "u_mvp");
        let u_lit = gl.get_uniform_location(&program, "u_lit");
        Ok(Self {
            gl,
            canvas,
            program,
            vao,
            buffer,
            u_mvp,
            u_lit,
        })
    }

    /// The canvas' size in CSS pixels.
    pub fn css_size(&self) -> (i32, i32) {
        (self.canvas.client_width(), self.canvas.client_height())
    }

    /// Draws the scene from the orbit viewpoint, sized to the canvas' CSS size.
    pub fn draw(&self, scene: &Scene, orbit: &Orbit) {
        let gl = &self.gl;
        let (w, h) = crate::dom::fit_canvas(&self.canvas);
        gl.viewport(0, 0, w as i32, h as i32);
        gl.clear_color(0.97, 0.975, 0.98, 1.0);
        gl.clear(Gl::COLOR_BUFFER_BIT | Gl::DEPTH_BUFFER_BIT);
        gl.enable(Gl::DEPTH_TEST);
        gl.use_program(Some(&self.program));
        gl.bind_vertex_array(Some(&self.vao));
        gl.bind_buffer(Gl::ARRAY_BUFFER, Some(&self.buffer));
        let mvp = orbit.view_projection(f64::from(w) / f64::from(h));
        gl.uniform_matrix4fv_with_f32_array(self.u_mvp.as_ref(), false, mvp.as_slice());
        for (verts, mode, lit) in [
            (&scene.triangles, Gl::TRIANGLES, 1.0),
            (&scene.lines, Gl::LINES, 0.0),
        ] {
            if verts.is_empty() {
                continue;
            }
            let data = as_bytes(verts);
            let array = js_sys::Float32Array::from(data.as_slice());
            gl.buffer_data_with_array_buffer_view(Gl::ARRAY_BUFFER, &array, Gl::DYNAMIC_DRAW);
            gl.uniform1f(self.u_lit.as_ref(), lit);
            gl.draw_arrays(mode, 0, verts.len() as i32);
        }
    }
}
