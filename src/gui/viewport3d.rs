//! The 3D viewport: an egui_wgpu paint callback. Its `prepare` uploads the frame's instances and
//! lines (one buffer write each) and renders them off screen with a depth buffer and 4× MSAA
//! (instanced draws: one for all bones, one for all joints, one for the lines); its `paint` copies
//! the picture into egui's pass. Orbit (drag), pan (right-drag), zoom (scroll), frame-all (A),
//! follow the selected person, click a skeleton to select the person everywhere.

use super::palette::person_colour;
use super::session::Session;
use crate::view3d::{self, meshes, Instance, LineVertex, Orbit, Skeletons};
use eframe::egui_wgpu;
use egui_wgpu::wgpu;
use egui_wgpu::wgpu::util::DeviceExt;

const SAMPLES: u32 = 4;
const DEPTH: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
const COLOUR: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;

/// The viewport's state in the session.
#[derive(Default)]
pub struct View3d {
    pub orbit: Orbit,
    pub follow: bool,
    pub trails: bool,
    pub skeletons: Option<Skeletons>,
    pub load_error: Option<String>,
    framed: bool,
    /// What the last frame drew: (bones, joints, line vertices).
    pub drawn: (usize, usize, usize),
    /// Where the last frame drew (screen rect) and with which view-projection.
    pub drawn_at: Option<(egui::Rect, glam::Mat4)>,
}

/// GPU objects, kept in egui_wgpu's callback resources.
pub struct Resources {
    mesh_pipeline: wgpu::RenderPipeline,
    line_pipeline: wgpu::RenderPipeline,
    blit_pipeline: wgpu::RenderPipeline,
    globals: wgpu::Buffer,
    globals_group: wgpu::BindGroup,
    blit_layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
    cylinder: (wgpu::Buffer, wgpu::Buffer, u32),
    sphere: (wgpu::Buffer, wgpu::Buffer, u32),
    instances: Option<(wgpu::Buffer, usize)>,
    lines: Option<(wgpu::Buffer, usize)>,
    target: Option<Target>,
}

struct Target {
    size: [u32; 2],
    msaa: wgpu::TextureView,
    depth: wgpu::TextureView,
    resolved: wgpu::TextureView,
    blit_group: wgpu::BindGroup,
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|f| f.to_le_bytes()).collect()
}

/// Installs the viewport's GPU resources (once, when the app starts on wgpu).
pub fn install(render_state: &egui_wgpu::RenderState) {
    let r = Resources::new(&render_state.device, render_state.target_format);
    render_state.renderer.write().callback_resources.insert(r);
}

impl Resources {
    fn new(device: &wgpu::Device, target_format: wgpu::TextureFormat) -> Resources {
        let shader = |name: &str, src: &str| {
            device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(name),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            })
        };
        let mesh = shader("mesh.wgsl", include_str!("../../shaders/mesh.wgsl"));
        let lines = shader("lines.wgsl", include_str!("../../shaders/lines.wgsl"));
        let blit = shader("blit.wgsl", include_str!("../../shaders/blit.wgsl"));
        let globals_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("view3d globals"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let globals = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("view3d globals"),
            size: 80,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let globals_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("view3d globals"),
            layout: &globals_layout,
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: globals.as_entire_binding() }],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("view3d"),
            bind_group_layouts: &[Some(&globals_layout)],
            immediate_size: 0,
        });
        let depth = Some(wgpu::DepthStencilState {
            format: DEPTH,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::Less),
            stencil: Default::default(),
            bias: Default::default(),
        });
        let msaa = wgpu::MultisampleState { count: SAMPLES, mask: !0, alpha_to_coverage_enabled: false };
        let colour_target =
            [Some(wgpu::ColorTargetState { format: COLOUR, blend: None, write_mask: wgpu::ColorWrites::ALL })];
        let mesh_vertex = wgpu::VertexBufferLayout {
            array_stride: 24,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3],
        };
        let instance = wgpu::VertexBufferLayout {
            array_stride: 80,
            step_mode: wgpu::VertexStepMode::Instance,
            attributes: &wgpu::vertex_attr_array![2 => Float32x4, 3 => Float32x4, 4 => Float32x4, 5 => Float32x4, 6 => Float32x4],
        };
        let mesh_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("view3d meshes"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &mesh,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                buffers: &[Some(mesh_vertex), Some(instance)],
            },
            primitive: wgpu::PrimitiveState { cull_mode: Some(wgpu::Face::Back), ..Default::default() },
            depth_stencil: depth.clone(),
            multisample: msaa,
            fragment: Some(wgpu::FragmentState {
                module: &mesh,
                entry_point: Some("fs"),
                compilation_options: Default::default(),
                targets: &colour_target,
            }),
            multiview_mask: None,
            cache: None,
        });
        let line_vertex = wgpu::VertexBufferLayout {
            array_stride: 28,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x4],
        };
        let line_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("view3d lines"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &lines,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                buffers: &[Some(line_vertex)],
            },
            primitive: wgpu::PrimitiveState { topology: wgpu::PrimitiveTopology::LineList, ..Default::default() },
            depth_stencil: depth,
            multisample: msaa,
            fragment: Some(wgpu::FragmentState {
                module: &lines,
                entry_point: Some("fs"),
                compilation_options: Default::default(),
                targets: &colour_target,
            }),
            multiview_mask: None,
            cache: None,
        });
        let blit_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("view3d blit"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: true },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
            ],
        });
        let blit_pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("view3d blit"),
            bind_group_layouts: &[Some(&blit_layout)],
            immediate_size: 0,
        });
        let blit_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("view3d blit"),
            layout: Some(&blit_pipeline_layout),
            vertex: wgpu::VertexState {
                module: &blit,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: Default::default(),
            depth_stencil: None,
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &blit,
                entry_point: Some("fs"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: target_format,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        let upload = |m: &meshes::Mesh, name: &str| {
            let v: Vec<f32> = m.vertices.iter().flatten().copied().collect();
            let vb = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(name),
                contents: &f32_bytes(&v),
                usage: wgpu::BufferUsages::VERTEX,
            });
            let idx: Vec<u8> = m.indices.iter().flat_map(|i| i.to_le_bytes()).collect();
            let ib = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(name),
                contents: &idx,
                usage: wgpu::BufferUsages::INDEX,
            });
            (vb, ib, m.indices.len() as u32)
        };
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        Resources {
            mesh_pipeline,
            line_pipeline,
            blit_pipeline,
            globals,
            globals_group,
            blit_layout,
            sampler,
            cylinder: upload(&meshes::cylinder(12), "cylinder"),
            sphere: upload(&meshes::sphere(6, 12), "sphere"),
            instances: None,
            lines: None,
            target: None,
        }
    }

    fn target(&mut self, device: &wgpu::Device, size: [u32; 2]) -> &Target {
        if self.target.as_ref().is_none_or(|t| t.size != size) {
            let tex = |format, samples, usage| {
                device
                    .create_texture(&wgpu::TextureDescriptor {
                        label: Some("view3d target"),
                        size: wgpu::Extent3d { width: size[0], height: size[1], depth_or_array_layers: 1 },
                        mip_level_count: 1,
                        sample_count: samples,
                        dimension: wgpu::TextureDimension::D2,
                        format,
                        usage,
                        view_formats: &[],
                    })
                    .create_view(&Default::default())
            };
            let attach = wgpu::TextureUsages::RENDER_ATTACHMENT;
            let resolved = tex(COLOUR, 1, attach | wgpu::TextureUsages::TEXTURE_BINDING);
            let blit_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("view3d blit"),
                layout: &self.blit_layout,
                entries: &[
                    wgpu::BindGroupEntry { binding: 0, resource: wgpu::BindingResource::TextureView(&resolved) },
                    wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::Sampler(&self.sampler) },
                ],
            });
            self.target = Some(Target {
                size,
                msaa: tex(COLOUR, SAMPLES, attach),
                depth: tex(DEPTH, SAMPLES, attach),
                resolved,
                blit_group,
            });
        }
        self.target.as_ref().expect("just made")
    }
}

/// Writes `bytes` into a vertex buffer that grows (doubling) as needed.
fn write_growing(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    slot: &mut Option<(wgpu::Buffer, usize)>,
    bytes: &[u8],
    label: &str,
) {
    if bytes.is_empty() {
        return;
    }
    if slot.as_ref().is_none_or(|(_, cap)| *cap < bytes.len()) {
        let cap = bytes.len().next_power_of_two().max(4096);
        let b = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: cap as u64,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        *slot = Some((b, cap));
    }
    queue.write_buffer(&slot.as_ref().expect("a buffer").0, 0, bytes);
}

/// One frame's drawing.
struct Frame3d {
    size_points: egui::Vec2,
    globals: Vec<f32>,
    instances: Vec<f32>,
    bones: u32,
    joints: u32,
    lines: Vec<f32>,
    line_vertices: u32,
}

impl egui_wgpu::CallbackTrait for Frame3d {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        screen: &egui_wgpu::ScreenDescriptor,
        encoder: &mut wgpu::CommandEncoder,
        resources: &mut egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        let Some(r) = resources.get_mut::<Resources>() else { return Vec::new() };
        let size = [
            ((self.size_points.x * screen.pixels_per_point).round() as u32).max(1),
            ((self.size_points.y * screen.pixels_per_point).round() as u32).max(1),
        ];
        queue.write_buffer(&r.globals, 0, &f32_bytes(&self.globals));
        write_growing(device, queue, &mut r.instances, &f32_bytes(&self.instances), "view3d instances");
        write_growing(device, queue, &mut r.lines, &f32_bytes(&self.lines), "view3d lines");
        r.target(device, size);
        let t = r.target.as_ref().expect("a target");
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("view3d"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &t.msaa,
                resolve_target: Some(&t.resolved),
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color { r: 0.07, g: 0.07, b: 0.08, a: 1.0 }),
                    store: wgpu::StoreOp::Discard,
                },
                depth_slice: None,
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &t.depth,
                depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
                stencil_ops: None,
            }),
            ..Default::default()
        });
        pass.set_bind_group(0, &r.globals_group, &[]);
        if self.line_vertices > 0 {
            if let Some((b, _)) = &r.lines {
                pass.set_pipeline(&r.line_pipeline);
                pass.set_vertex_buffer(0, b.slice(..));
                pass.draw(0..self.line_vertices, 0..1);
            }
        }
        if let Some((inst, _)) = &r.instances {
            pass.set_pipeline(&r.mesh_pipeline);
            pass.set_vertex_buffer(1, inst.slice(..));
            // all bones in one instanced draw, all joints in another
            for (mesh, range) in [(&r.cylinder, 0..self.bones), (&r.sphere, self.bones..self.bones + self.joints)] {
                if range.is_empty() {
                    continue;
                }
                pass.set_vertex_buffer(0, mesh.0.slice(..));
                pass.set_index_buffer(mesh.1.slice(..), wgpu::IndexFormat::Uint16);
                pass.draw_indexed(0..mesh.2, 0, range);
            }
        }
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        resources: &egui_wgpu::CallbackResources,
    ) {
        let Some(r) = resources.get::<Resources>() else { return };
        let Some(t) = &r.target else { return };
        pass.set_pipeline(&r.blit_pipeline);
        pass.set_bind_group(0, &t.blit_group, &[]);
        pass.draw(0..3, 0..1);
    }
}

fn linear(c: egui::Color32) -> [f32; 4] {
    let [r, g, b, a] = c.to_array();
    [r as f32 / 255.0, g as f32 / 255.0, b as f32 / 255.0, a as f32 / 255.0]
}

/// The viewport panel.
pub fn viewport(ui: &mut egui::Ui, s: &mut Session, wgpu_available: bool) {
    if s.view3d.skeletons.is_none() && s.view3d.load_error.is_none() {
        load_skeletons(s);
    }
    ui.horizontal_wrapped(|ui| {
        ui.checkbox(&mut s.view3d.follow, "follow the selected person");
        ui.checkbox(&mut s.view3d.trails, "trails");
        if ui.button("Frame all (A)").clicked() {
            frame_all(s);
        }
        let (b, j, l) = s.view3d.drawn;
        // each hint whole: on a narrow window the next one goes to a second line
        let hint = |ui: &mut egui::Ui, text: String| {
            ui.add(egui::Label::new(egui::RichText::new(text).weak()).wrap_mode(egui::TextWrapMode::Extend))
        };
        hint(ui, format!("{b} bones · {j} joints · {} lines", l / 2));
        hint(ui, "drag: orbit · right-drag: pan · scroll: zoom · click: select".into());
        hint(ui, "darker: unsure (confidence < 0.5)".into()).on_hover_text(
            "joints one view or none saw, placed by the priors: within 5 cm of the truth 38–61 % of the time \
             on synthetic scenes, against 97–99 % for the others (BENCHMARKS.md)",
        );
    });
    if let Some(e) = &s.view3d.load_error {
        ui.colored_label(egui::Color32::LIGHT_RED, e);
    }
    let rect = ui.available_rect_before_wrap();
    let response = ui.allocate_rect(rect, egui::Sense::click_and_drag());
    if !wgpu_available {
        ui.painter().text(
            rect.center(),
            egui::Align2::CENTER_CENTER,
            "the 3D viewport needs the wgpu renderer",
            egui::FontId::proportional(14.0),
            egui::Color32::GRAY,
        );
        return;
    }
    if !s.view3d.framed {
        frame_all(s);
        s.view3d.framed = true;
    }
    // interaction
    if response.dragged_by(egui::PointerButton::Primary) {
        let d = response.drag_delta();
        s.view3d.orbit.rotate(d.x, d.y);
    }
    if response.dragged_by(egui::PointerButton::Secondary) {
        let d = response.drag_delta();
        s.view3d.orbit.pan(d.x, d.y, rect.height());
    }
    if response.hovered() {
        let scroll = ui.input(|i| i.smooth_scroll_delta.y);
        if scroll != 0.0 {
            s.view3d.orbit.zoom((-scroll * 0.002).exp());
        }
        if ui.input(|i| i.key_pressed(egui::Key::A)) {
            frame_all(s);
        }
    }
    let layout = s.scene.layout.unwrap_or(crate::scene::Layout::Coco18);
    let now: Vec<(i64, Vec<Option<glam::Vec3>>)> =
        s.view3d.skeletons.as_ref().map(|k| k.at(s.play.t).to_vec()).unwrap_or_default();
    if s.view3d.follow {
        if let Some(c) = s.selection.people.first().and_then(|&p| s.view3d.skeletons.as_ref()?.centre_of(s.play.t, p)) {
            s.view3d.orbit.target = c;
        }
    }
    let aspect = rect.width() / rect.height().max(1.0);
    let vp = s.view3d.orbit.view_proj(aspect);
    if response.clicked() {
        if let Some(pos) = response.interact_pointer_pos() {
            let px = [pos.x - rect.min.x, pos.y - rect.min.y];
            match view3d::pick_person(&now, vp, [rect.width(), rect.height()], px, 12.0) {
                Some(p) => {
                    s.selection = Default::default();
                    s.selection.people = vec![p];
                }
                None => s.selection = Default::default(),
            }
        }
    }
    let colour = |p: i64| linear(person_colour(p));
    let t = s.play.t;
    let unsure = |p: i64, j: usize| s.view3d.skeletons.as_ref().is_some_and(|k| k.is_unsure(t, p, j));
    let (bones, joints) = view3d::skeleton_instances(&now, layout, &colour, &s.selection.people, &unsure);
    let half = s
        .view3d
        .skeletons
        .as_ref()
        .and_then(|k| k.bounds())
        .map_or(6.0, |(lo, hi)| lo.abs().max(hi.abs()).truncate().max_element().ceil() + 1.0);
    let mut lines = view3d::scene_lines(&s.scene, half, 0.4, &|c| linear(person_colour(c as i64 + 101)));
    if s.view3d.trails {
        if let Some(k) = &s.view3d.skeletons {
            let fps = s.review.timeline.reference_fps.max(1.0);
            lines.extend(view3d::trail_lines(k, s.play.t, (3.0 * fps) as i64, &colour));
        }
    }
    let eye = s.view3d.orbit.eye();
    let light = ((eye - s.view3d.orbit.target).normalize_or_zero() + glam::Vec3::Z * 0.6).normalize_or_zero();
    let mut globals: Vec<f32> = vp.to_cols_array().to_vec();
    globals.extend([light.x, light.y, light.z, 0.0]);
    let flat = |v: &[Instance]| -> Vec<f32> {
        v.iter().flat_map(|i| i.model.iter().flatten().copied().chain(i.colour)).collect()
    };
    let mut instances = flat(&bones);
    instances.extend(flat(&joints));
    let line_data: Vec<f32> = lines.iter().flat_map(|l: &LineVertex| l.pos.into_iter().chain(l.colour)).collect();
    s.view3d.drawn = (bones.len(), joints.len(), lines.len());
    s.view3d.drawn_at = Some((rect, vp));
    let frame = Frame3d {
        size_points: rect.size(),
        globals,
        instances,
        bones: bones.len() as u32,
        joints: joints.len() as u32,
        lines: line_data,
        line_vertices: lines.len() as u32,
    };
    ui.painter().add(egui_wgpu::Callback::new_paint_callback(rect, frame));
    if now.is_empty() {
        let text = if s.view3d.skeletons.as_ref().is_some_and(|k| !k.frames.is_empty()) {
            "no skeletons at this frame"
        } else {
            "no 3D skeletons yet: run the reconstruct stage"
        };
        ui.painter().text(
            rect.center_top() + egui::vec2(0.0, 20.0),
            egui::Align2::CENTER_TOP,
            text,
            egui::FontId::proportional(13.0),
            egui::Color32::GRAY,
        );
    }
}

fn frame_all(s: &mut Session) {
    let bounds = s.view3d.skeletons.as_ref().and_then(|k| k.bounds());
    let cams: Vec<glam::Vec3> = s
        .scene
        .cameras
        .iter()
        .filter(|c| c.calibrated)
        .map(|c| {
            let p = c.pose(0).centre();
            glam::Vec3::new(p.x as f32, p.y as f32, p.z as f32)
        })
        .collect();
    let mut pts: Vec<glam::Vec3> = cams;
    if let Some((lo, hi)) = bounds {
        pts.extend([lo, hi]);
    }
    if let Some(&first) = pts.first() {
        let (lo, hi) = pts.iter().fold((first, first), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
        s.view3d.orbit.frame(lo, hi);
    }
}

pub fn load_skeletons(s: &mut Session) {
    let path = s.out.join("skeletons3d.csv");
    let layout = s.scene.layout.unwrap_or(crate::scene::Layout::Coco18);
    if !path.exists() {
        s.view3d.skeletons = Some(Skeletons::default());
        return;
    }
    match crate::io::truth_csv::read_skeletons(&path) {
        Ok(rows) => s.view3d.skeletons = Some(Skeletons::from_rows(&rows, layout)),
        Err(e) => s.view3d.load_error = Some(e.to_string()),
    }
}
