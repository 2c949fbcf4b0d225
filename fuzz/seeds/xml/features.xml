<?xml version="1.0" encoding="utf-8"?>
<!-- every tag and attribute form the parser knows -->
<scene version="3.0.0" id="root">
    <default name="spp" value="16"/>
    <default name="res" value="32"/>
    <default name="name" value="fov"/>
    <boolean name="allow_thread_reordering" value="false"/>
    <integrator type="path">
        <integer name="max_depth" value="-1"/>
        <boolean name="hide_emitters" value="TRUE"/>
    </integrator>
    <sensor type="perspective">
        <float name="$name" value="45"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="0, 0, -4" target="0 0 0" up="0,1,0"/>
            <scale value="1"/>
            <rotate y="1" angle="0"/>
            <translate x="0"/>
            <matrix value="1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
            <integer name="seed" value="1"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="gaussian"><float name="stddev" value="0.5"/></rfilter>
        </film>
    </sensor>
    <texture type="checkerboard" id="tex">
        <rgb name="color0" value="0.1"/>
        <spectrum name="color1" value="0.9"/>
        <transform name="to_uv"><scale x="4" y="4"/></transform>
    </texture>
    <alias id="tex" as="tex2"/>
    <bsdf type="twosided" id="mat">
        <bsdf type="diffuse"><ref name="reflectance" id="tex2"/></bsdf>
    </bsdf>
    <bsdf type="roughconductor" id="metal">
        <string name="material" value="Au"/>
        <float name="alpha" value="0.1"/>
        <spectrum type="srgb" name="specular_reflectance"><rgb name="color" value="1 1 1"/></spectrum>
    </bsdf>
    <emitter type="constant"><rgb name="radiance" value="0.5, 0.5, 0.5"/></emitter>
    <emitter type="point">
        <point name="position" x="0" y="1" z="0"/>
        <rgb name="intensity" value="1"/>
    </emitter>
    <emitter type="area" id="light"><rgb name="radiance" value="10"/></emitter>
    <shape type="sphere">
        <point name="center" value="0 0 0"/>
        <float name="radius" value="0.5"/>
        <ref id="mat"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate value="1, 0, 0" angle="-90"/><translate value="0 -1 0"/></transform>
        <ref id="metal"/>
        <ref id="light"/>
    </shape>
    <shape type="cube"><boolean name="flip_normals" value="true"/><bsdf type="diffuse"/></shape>
    <shape type="disk"><vector name="v" value="0 0 1"/><emitter type="area"><rgb name="radiance" value="1"/></emitter></shape>
    <shape type="obj"><string name="filename" value="mesh.obj"/><boolean name="face_normals" value="true"/></shape>
    <shape type="ply" id="p"><string name="filename" value="mesh.ply"/></shape>
</scene>
