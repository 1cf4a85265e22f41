// An OPC UA client written with node-opcua (not by us): logs in to the moldosc
// testbed over Basic256Sha256 SignAndEncrypt, checks a refused password and a
// refused NaN write, then closes a P loop on the piston for a few seconds.
// Usage: node p_loop_client.js ENDPOINT USER PASSWORD SECONDS GAIN AMPLITUDE FREQUENCY OUT.json
"use strict";
const fs = require("fs");
const {
  OPCUAClient, MessageSecurityMode, SecurityPolicy, UserTokenType, AttributeIds, DataType, StatusCodes,
} = require("node-opcua");

const [endpoint, user, password, seconds, gain, amplitude, frequency, out] = process.argv.slice(2);

function client() {
  return OPCUAClient.create({
    applicationName: "moldosc node-opcua test client",
    securityMode: MessageSecurityMode.SignAndEncrypt,
    securityPolicy: SecurityPolicy.Basic256Sha256,
    endpointMustExist: false,
    connectionStrategy: { maxRetry: 1, initialDelay: 200, maxDelay: 500 },
  });
}

async function nodeIds(session) {
  const namespaces = (await session.read({ nodeId: "i=2255", attributeId: AttributeIds.Value })).value.value;
  const ns = namespaces.indexOf("urn:moldosc:testbed");
  const path = (p) => `/${ns}:Testbed/${p.map((x) => `${ns}:${x}`).join("/")}`;
  const resolve = async (p) => {
    const r = await session.translateBrowsePath({
      startingNode: "i=85",
      relativePath: require("node-opcua").makeRelativePath(path(p)),
    });
    if (!r.targets || r.targets.length === 0) throw new Error(`no node ${path(p)}`);
    return r.targets[0].targetId.toString();
  };
  const testbed = await session.translateBrowsePath({
    startingNode: "i=85", relativePath: require("node-opcua").makeRelativePath(`/${ns}:Testbed`),
  });
  return { xp: await resolve(["Measurements", "x_p"]), t: await resolve(["Measurements", "sim_time"]),
           u: await resolve(["Inputs", "u"]), stop: await resolve(["Stop"]),
           testbed: testbed.targets[0].targetId.toString() };
}

(async () => {
  const result = { refusedPassword: false, nanWrite: null, trace: [] };
  // 1. A wrong password is refused.
  const c1 = client();
  await c1.connect(endpoint);
  try {
    await c1.createSession({ type: UserTokenType.UserName, userName: user, password: password + "x" });
  } catch (e) {
    result.refusedPassword = true;
  }
  await c1.disconnect();
  // 2. The right one logs in; a NaN write is refused; the P loop runs.
  const c2 = client();
  await c2.connect(endpoint);
  const session = await c2.createSession({ type: UserTokenType.UserName, userName: user, password });
  const ids = await nodeIds(session);
  const write = (value) => session.write({ nodeId: ids.u, attributeId: AttributeIds.Value,
                                           value: { value: { dataType: DataType.Double, value } } });
  result.nanWrite = (await write(NaN)).name;
  const K = Number(gain), A = Number(amplitude), f = Number(frequency);
  let t = 0;
  while (t < Number(seconds)) {
    const values = await session.read([{ nodeId: ids.t, attributeId: AttributeIds.Value },
                                       { nodeId: ids.xp, attributeId: AttributeIds.Value }]);
    t = values[0].value.value;
    const x = values[1].value.value;
    const u = Math.max(-1e-3, Math.min(1e-3, K * (A * Math.sin(2 * Math.PI * f * t) - x)));
    const status = await write(u);
    if (status !== StatusCodes.Good) throw new Error(`write refused: ${status.name}`);
    // When the write is known to be in: the sim time read right after it.
    const applied = (await session.read({ nodeId: ids.t, attributeId: AttributeIds.Value })).value.value;
    result.trace.push([t, x, applied]);
    await new Promise((r) => setTimeout(r, 5));
  }
  // Done: stop the testbed rather than leave the valve at the last command.
  const stopped = await session.call({ objectId: ids.testbed, methodId: ids.stop, inputArguments: [] });
  result.stopStatus = stopped.statusCode.name;
  await session.close();
  await c2.disconnect();
  fs.writeFileSync(out, JSON.stringify(result));
})().catch((e) => { console.error(e); process.exit(1); });
